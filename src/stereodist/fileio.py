"""Atomic file writes: a file at its final path is either the old one or the whole new one.

Every writer of stereodist (rig files, board PDF/SVG, reports, simulated datasets,
videos, selections) writes to a temporary file in the same folder and renames it over
the target (``os.replace``, atomic on POSIX and Windows within one file system). A
crash, a full disk or an exception half-way leaves the previous file (or none), never
a truncated rig that loads as garbage; the temporary file is removed on error.

The temporary name keeps the target's suffix (``.rig.yaml`` -> ``.rig.tmp-1a2b3c.yaml``)
because OpenCV chooses the format from it (``FileStorage``, ``imwrite``,
``VideoWriter``). An ``OSError`` about the temporary file is raised naming the final
file (:func:`final_name`): a message never shows a temporary name.

SYNOPSIS
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_write(d / "a.txt") as f:
    ...     _ = f.write("complete")
    >>> (d / "a.txt").read_text()
    'complete'
    >>> try:
    ...     with atomic_write(d / "a.txt") as f:
    ...         _ = f.write("half")
    ...         raise RuntimeError("crash")
    ... except RuntimeError:
    ...     pass
    >>> (d / "a.txt").read_text(), sorted(p.name for p in d.iterdir())
    ('complete', ['a.txt'])
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from stereodist.errors import DataFileError

__all__ = [
    "atomic_path",
    "atomic_write",
    "check_header",
    "final_name",
    "imwrite",
    "read_json_object",
    "write_bytes",
    "write_text",
]

_TEMP = re.compile(r"^\.(?P<stem>.*)\.tmp-[0-9a-f]+(?P<suffix>\.[^.]*)?$")


def _temp_name(path: Path) -> Path:
    token = f"{os.getpid():x}{secrets.token_hex(3)}"
    return path.with_name(f".{path.stem}.tmp-{token}{path.suffix}")


def final_name(path: str | os.PathLike[str]) -> str:
    """The file a temporary name of :func:`atomic_path` stands for (other names as they are).

    >>> final_name("/x/.rig.tmp-1a2b3c4d.yaml"), final_name("/x/rig.yaml")
    ('/x/rig.yaml', '/x/rig.yaml')
    """
    p = Path(os.fsdecode(path))
    m = _TEMP.match(p.name)
    if m is None:
        return str(p)
    return str(p.with_name(m["stem"] + (m["suffix"] or "")))


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, fsync: bool = True) -> Iterator[Path]:
    """A temporary path next to ``path`` to write to; renamed over ``path`` on success.

    For writers that take a file name (``cv2.FileStorage``, ``cv2.imwrite``,
    ``cv2.VideoWriter``, ``savefig``, ``tarfile.open``). The parent folder is created.
    The temporary file is removed if the block raises or leaves no file.

    ARGUMENTS
        path: the final file. fsync: flush the file to disk before the rename (a power
        cut then leaves the old or the new file, not an empty one).

    RETURNED VALUE (of the context manager)
        The temporary ``Path`` (same folder, same suffix).
    """
    final = Path(path)
    tmp = _temp_name(final)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"{final}: the writer produced no file")
        if fsync:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, final)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if exc.filename is not None and final_name(exc.filename) != os.fsdecode(exc.filename):
            # the error names the temporary file: name the file the user asked for
            raise type(exc)(exc.errno, exc.strerror, str(final)) from None
        raise
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_write(
    path: str | os.PathLike[str], mode: str = "w", *, encoding: str | None = "utf-8", **kw: Any
) -> Iterator[IO[Any]]:
    """``open(path, mode)`` that only replaces ``path`` when the block completes.

    ARGUMENTS
        path: the final file. mode: ``"w"`` (text, default ``encoding="utf-8"``) or
        ``"wb"``. kw: passed to ``open`` (e.g. ``newline=""``).
    """
    if mode not in ("w", "wb", "wt"):
        raise ValueError(f"atomic_write: mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp:
        enc = None if "b" in mode else encoding
        with open(tmp, mode, encoding=enc, **kw) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())


def write_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8") -> None:
    """Atomic ``Path.write_text``."""
    with atomic_write(path, "w", encoding=encoding) as f:
        f.write(text)


def write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Atomic ``Path.write_bytes``."""
    with atomic_write(path, "wb") as f:
        f.write(data)


def imwrite(path: str | os.PathLike[str], image: Any, params: list[int] | None = None) -> bool:
    """Atomic ``cv2.imwrite``: False (and no file) when OpenCV cannot write it."""
    import cv2

    try:
        with atomic_path(path) as tmp:
            if not cv2.imwrite(str(tmp), image, params or []):
                raise _NotWritten
    except (_NotWritten, cv2.error):  # cv2.error: e.g. an empty image
        return False
    return True


class _NotWritten(Exception):
    pass


# ---------------------------------------------------------------------------- reading
def read_json_object(
    path: str | os.PathLike[str], error: type[DataFileError], *, hint: str
) -> dict:
    """The JSON object of a UTF-8 file, or ``error(path, problem)`` naming the defect.

    SYNOPSIS
        doc = read_json_object(path, TaughtPointFileError, hint="teach one with ...")

    ARGUMENTS
        path: the file. error: the file kind's error class (a :class:`~stereodist.errors.DataFileError`).
        hint: what to do when the file is missing (``"no such file (<hint>)"``).

    RETURNED VALUE
        The decoded object (a ``dict``). Raises ``error`` with one of: ``no such file
        (<hint>)``, ``not a text file``, ``not JSON (<reason>, line <n>)``, ``expected a
        JSON object, got <type>``.
    """
    p = Path(path)
    if not p.is_file():
        raise error(p, f"no such file ({hint})")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise error(p, "not a text file") from exc
    except json.JSONDecodeError as exc:
        raise error(p, f"not JSON ({exc.msg}, line {exc.lineno})") from exc
    if not isinstance(doc, dict):
        raise error(p, f"expected a JSON object, got {type(doc).__name__}")
    return doc


def check_header(
    doc: dict,
    path: str | os.PathLike[str],
    error: type[DataFileError],
    *,
    schema: str,
    reads: str = "reads",
) -> None:
    """The header of a stereodist JSON file: ``schema`` (``"<name>/<version>"``),
    ``units`` ``"mm"``, ``frame`` ``"L"``; else ``error(path, problem)``.

    ARGUMENTS
        doc: the file's object (:func:`read_json_object`). path, error: as there.
        schema: the one version this reader reads. reads: the words before it in the
            message about another version (``"schema version '…/2' not supported
            (<reads> '…/1')"``).
    """
    p = Path(path)
    name = schema.rsplit("/", 1)[0]
    got = doc.get("schema")
    if not isinstance(got, str) or not got.startswith(name + "/"):
        raise error(p, f"schema is {got!r}, expected {schema!r}")
    if got != schema:
        raise error(p, f"schema version {got!r} not supported ({reads} {schema!r})")
    if doc.get("units") != "mm":
        raise error(p, f"units is {doc.get('units')!r}, expected 'mm'")
    if doc.get("frame") != "L":
        raise error(p, f"frame is {doc.get('frame')!r}, expected 'L'")
