"""Benchmarks: figures and ratios against a baseline measured in the same run.

- ``stereodist.bench.calibration``: corner detection (board / boardless frames, 1 vs 2
  workers, fail-fast) and end-to-end calibration of the seed's 240 pairs.

Each module has ``run(...) -> dict`` (used by ``stereodist bench``) and a ``main()``
(``python -m stereodist.bench.<name>``).
"""
