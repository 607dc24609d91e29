"""Every command and option the README shows exists in that command's ``--help``.

The README's command table and its inline commands are parsed (not copied here), so
a README that promises an option the command lacks (issue 11: rectify's "Hartley's
method as an option") fails this test.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from stereodist.cli.main import COMMANDS, main

README = Path(__file__).resolve().parents[2] / "README.md"
_CODE = re.compile(r"`([^`]+)`")
_CMD = re.compile(r"(?:^|[\s(])stereodist (?P<cmd>[a-z]+)\b")
_OPT = re.compile(r"(?<![\w-])(--[a-z][a-z0-9-]*)")


def readme_commands() -> dict[str, set[str]]:
    """``{command: {options}}`` of every inline command in README.md.

    A table row's backticked snippets without ``stereodist`` (``/ `--advise ...` ``)
    belong to the command named before them in that row.
    """
    found: dict[str, set[str]] = {}
    for line in README.read_text(encoding="utf-8").splitlines():
        current: str | None = None
        for snippet in _CODE.findall(line):
            snippet = snippet.replace("\\|", "|")
            starts = list(_CMD.finditer(snippet))
            if not starts and current is None:
                continue
            pieces = (
                [(current, snippet)]
                if not starts
                else [
                    (
                        m.group("cmd"),
                        snippet[m.end() : starts[k + 1].start() if k + 1 < len(starts) else None],
                    )
                    for k, m in enumerate(starts)
                ]
            )
            for cmd, text in pieces:
                if cmd not in COMMANDS:
                    continue
                found.setdefault(cmd, set()).update(_OPT.findall(text))
                current = cmd
    return found


def test_the_readme_names_commands():
    cmds = readme_commands()
    # the table lists these; a parser that finds nothing would make the test below vacuous
    assert {"calibrate", "rectify", "measure", "live", "pattern", "bench"} <= set(cmds)
    assert "--method" in cmds["rectify"] or "--crop" in cmds["rectify"]


@pytest.mark.parametrize(("cmd", "options"), sorted(readme_commands().items()))
def test_every_readme_option_is_in_help(cmd, options, capsys):
    assert main([cmd, "--help"]) == 0
    help_text = capsys.readouterr().out
    missing = sorted(o for o in options if not re.search(rf"(?<![\w-]){re.escape(o)}\b", help_text))
    assert not missing, f"README shows {missing} for 'stereodist {cmd}', its --help does not"


def test_rectify_offers_hartley_as_the_readme_says(capsys):
    text = README.read_text(encoding="utf-8")
    assert "Hartley" in text
    assert main(["rectify", "--help"]) == 0
    assert "--method {bouguet,hartley}" in capsys.readouterr().out
