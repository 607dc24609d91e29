"""The rim tests' rendered approaches, rendered and measured once per test session.

A look's clean approach (``bench.rim_matrix.render_look``: MJPG videos and truth, about a
second of CPU per pair) is what most cup-rim tests read, several of them the same look
over a different number of pairs. The simulator's pairs depend only on their index
(frame ``k`` of a 12-pair approach is frame ``k`` of a 61-pair one, pixel for pixel),
and the pipeline is causal (pair ``k``'s message depends on pairs ``0..k`` only), so a
test that reads the first ``n`` pairs reads a prefix of the longest approach any test
reads (:data:`LONGEST`). :class:`Approaches` renders that once into a folder shared by
the pytest-xdist workers of the session (a file lock per look, so one worker renders
while the other waits), measures it once per cup-rim spec (a pickle beside it), and
hands out prefixes. tests/targets/test_approaches.py checks both premises.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import pickle
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from stereodist.bench.rim_matrix import _read_pairs, approach_rows, render_look

# The longest approach (pairs at the matrix's 15 fps) any test reads of these looks.
LONGEST = {"random-5": 61, "grey": 36, "white-dark": 53}


def shared_folder(tmp_path_factory: Any) -> Path:
    """The session's folder every xdist worker sees (the workers' base temp folders'
    parent; the base temp folder itself without xdist)."""
    base = Path(tmp_path_factory.getbasetemp())
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    out = root / "rim-approaches"
    out.mkdir(exist_ok=True)
    return out


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


class Approaches:
    """Prefixes of the looks' longest approaches (rendered and measured once per session)."""

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self._rows: dict[tuple[str, str], list[Any]] = {}

    def _longest(self, look: str, pairs: int) -> int:
        n = LONGEST.get(look)
        if n is None or pairs > n:
            raise ValueError(f"{look!r} over {pairs} pairs: add it to approaches.LONGEST")
        return n

    def root(self, look: str, pairs: int) -> Path:
        """The folder of the look's longest approach (``render_look``), rendered once."""
        n = self._longest(look, pairs)
        with _locked(self.folder / f"{look}.lock"):
            return render_look(look, self.folder, pairs=n)

    def pairs(self, look: str, pairs: int, decode: str = "grey") -> tuple[list, dict, Path]:
        """As ``bench.rim_matrix.rendered_pairs(look, ..., pairs=pairs)``: ``(the first
        ``pairs`` frame pairs, truth.json with only their frames, the folder)``."""
        root = self.root(look, pairs)
        truth = json.loads((root / "truth.json").read_text())
        truth["frames"] = truth["frames"][:pairs]
        truth["n_pairs"] = truth["n_frames"] = pairs
        return _read_pairs(root, decode)[:pairs], truth, root

    def rows(
        self, look: str, pairs: int, specs: Sequence[str] = ("cup-rim", "cup-rim:40")
    ) -> dict[str, list[Any]]:
        """As ``bench.rim_matrix.approach_rows(look, ..., pairs=pairs, specs=specs)``:
        per spec the first ``pairs`` rows of the longest approach's."""
        n = self._longest(look, pairs)
        out = {}
        for spec in specs:
            if (look, spec) not in self._rows:
                path = self.folder / f"{look}-{n}-{spec.replace(':', '_')}.rows.pkl"
                with _locked(self.folder / f"{look}.lock"):
                    if not path.is_file():
                        rows = approach_rows(look, self.folder, pairs=n, specs=(spec,))[spec]
                        tmp = path.with_suffix(".tmp")
                        tmp.write_bytes(pickle.dumps(rows))
                        tmp.replace(path)
                self._rows[look, spec] = pickle.loads(path.read_bytes())
            out[spec] = self._rows[look, spec][:pairs]
        return out
