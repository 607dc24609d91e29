"""``stereodist`` entry point: dispatch to ``stereodist.cli.<command>``.

Every :class:`stereodist.errors.StereodistError` becomes a one-line message on
stderr and exit code 2; no traceback reaches the user for expected failures.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# command name -> module name under stereodist.cli (import is lazy)
COMMANDS: dict[str, str] = {
    "demo": "demo",
    "simulate": "simulate",
    "calibrate": "calibrate",
    "rectify": "rectify",
    "measure": "measure",
    "experiments": "experiments",
    "pattern": "pattern",
    "select": "select",
    "report": "report",
    "export": "export",
    "import": "import_",
    "live": "live",
    "bench": "bench",
    "teach": "teach",
    "models": "models",
}


def _load(module: str):
    return importlib.import_module(f"stereodist.cli.{module}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stereodist",
        description="Close-range (5-30 cm) stereo distance measurement. "
        "Run 'stereodist demo' for a tour on the built-in simulated rig.",
    )
    from stereodist import __version__

    parser.add_argument("--version", action="version", version=f"stereodist {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in COMMANDS.items():
        try:
            mod = _load(module)
        except ModuleNotFoundError as exc:
            if exc.name != f"stereodist.cli.{module}":
                raise
            continue  # command not built yet
        p = sub.add_parser(
            name,
            help=mod.HELP,
            description=getattr(mod, "DESCRIPTION", mod.HELP),
            epilog=getattr(mod, "EPILOG", None),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from stereodist.errors import StereodistError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 1
    try:
        return int(args._run(args) or 0)
    except StereodistError as exc:
        print(f"stereodist {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"stereodist {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
