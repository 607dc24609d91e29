"""JSON lines: one measurement message per line, to stdout or a file.

SYNOPSIS
    >>> import io
    >>> buf = io.StringIO()
    >>> with JsonLinesPublisher(buf) as out:
    ...     out.publish({"schema": "stereodist.measurement/1", "frame": 0})
    >>> buf.getvalue()
    '{"schema":"stereodist.measurement/1","frame":0}\\n'
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from stereodist.errors import InputError
from stereodist.outputs.base import PublisherBase
from stereodist.outputs.schema import to_json

if TYPE_CHECKING:
    from stereodist.sources.base import FramePair


class JsonLinesPublisher(PublisherBase):
    """Write each message as one compact JSON line, flushed at once (a pipe sees it live).

    ARGUMENTS
        target: ("-", path or text stream)
            ``"-"`` is standard output; a path is created/truncated (``append=True`` to
            append; ``exclusive=True``: created only if it does not exist); a stream is
            written to and not closed.
    """

    #: only the messages: the runner may decode grey images for grey-only targets
    uses_images = False

    def __init__(
        self, target: str | Path | IO[str], *, append: bool = False, exclusive: bool = False
    ) -> None:
        self._owned = False
        if isinstance(target, str | Path):
            if str(target) == "-":
                self._stream: IO[str] = sys.stdout
                self.name = "<stdout>"
            else:
                # exclusive: a new file, or a device/pipe (/dev/null, a FIFO) written as is
                special = os.path.exists(target) and not os.path.isfile(target)
                mode = "a" if append else "x" if exclusive and not special else "w"
                try:
                    self._stream = open(target, mode, encoding="utf-8")
                except FileExistsError:
                    raise InputError(
                        f"--json-lines {target}: exists (created by another process after "
                        "the check)"
                    ) from None
                except OSError as exc:
                    raise InputError(
                        f"--json-lines {target}: cannot open ({exc.strerror})"
                    ) from exc
                self._owned = True
                self.name = str(target)
        else:
            self._stream = target
            self.name = getattr(target, "name", "<stream>")
        self.count = 0

    def publish(self, msg: dict[str, Any], *, pair: FramePair | None = None) -> None:
        """Write one message line and flush."""
        self._stream.write(to_json(msg) + "\n")
        self._stream.flush()
        self.count += 1

    def close(self) -> None:
        if self._owned and not self._stream.closed:
            self._stream.close()
