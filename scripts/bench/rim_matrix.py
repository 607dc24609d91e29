#!/usr/bin/env python
"""The cup-rim matrix of issue 17: per cup appearance, VALID share, worst error, worst
error/σ, off readings, cold-start search, time to contact (docs/rim-matrix.md).

SYNOPSIS
    python scripts/bench/rim_matrix.py                         # the first 10 looks, both :R
    python scripts/bench/rim_matrix.py --looks white,navy --no-radius
    python scripts/bench/rim_matrix.py --looks all --json matrix.json
    python scripts/bench/rim_matrix.py --random 5               # 5 looks nobody tuned on

Renders are cached in ``--cache`` (keyed by every parameter of the look and the
render), so a second run only measures. Prints the Markdown table (stdout) and writes
the rows as JSON (``--json``, per-pair data included).
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def main(argv: list[str] | None = None) -> int:
    from stereodist.bench.rim_matrix import (
        PAIRS,
        format_summary,
        format_table,
        rim_matrix,
        summary,
    )
    from stereodist.errors import InputError
    from stereodist.sim.looks import FIRST_LOOKS, look_names

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--looks", default=",".join(FIRST_LOOKS), help="names, or 'all'")
    ap.add_argument("--random", type=int, default=0, metavar="N", help="add random-0..N-1")
    ap.add_argument("--random-start", type=int, default=0, metavar="K")
    ap.add_argument("--pairs", type=int, default=PAIRS)
    ap.add_argument("--cold-starts", type=int, default=8)
    ap.add_argument("--no-radius", action="store_true", help="only cup-rim (no :R)")
    ap.add_argument("--only-radius", action="store_true", help="only cup-rim:R")
    ap.add_argument("--cache", default="/tmp/stereodist_rim_matrix")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None, metavar="FILE")
    ap.add_argument(
        "--from-json", default=None, metavar="FILE", help="print a saved run's table and totals"
    )
    a = ap.parse_args(argv)
    if a.from_json:
        try:
            with open(a.from_json) as f:
                saved = json.load(f)
        except (OSError, ValueError) as exc:
            print(f"rim_matrix: {a.from_json}: {exc}", file=sys.stderr)
            return 1
        print(format_table(saved))
        print()
        print(format_summary(summary(saved)))
        return 0
    looks = look_names() if a.looks == "all" else [s for s in a.looks.split(",") if s]
    looks += [f"random-{k}" for k in range(a.random_start, a.random_start + a.random)]
    flags: tuple[bool, ...] = (False, True)
    if a.no_radius:
        flags = (False,)
    elif a.only_radius:
        flags = (True,)
    t0 = time.perf_counter()
    try:
        rows = rim_matrix(
            looks,
            pairs=a.pairs,
            radius_known=flags,
            cache_dir=a.cache,
            cold_starts=a.cold_starts,
            workers=a.workers,
            progress=True,
        )
    except InputError as exc:
        print(f"rim_matrix: {exc}", file=sys.stderr)
        return 1
    print(format_table(rows))
    print()
    print(format_summary(summary(rows)))
    print(f"\n{len(rows)} rows in {time.perf_counter() - t0:.0f} s wall", file=sys.stderr)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
