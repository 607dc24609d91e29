"""The base class of every publisher: ``publish`` and ``close``, and ``with`` closes it.

SYNOPSIS
    >>> class Collect(PublisherBase):
    ...     def __init__(self):
    ...         self.msgs, self.closed = [], False
    ...     def publish(self, msg):
    ...         self.msgs.append(msg)
    ...     def close(self):
    ...         self.closed = True
    >>> with Collect() as out:
    ...     out.publish({"frame": 0})
    >>> out.msgs, out.closed
    ([{'frame': 0}], True)
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from types import TracebackType
from typing import Any, Self


class PublisherBase(ABC):
    """A :class:`~stereodist.outputs.Publisher` that is its own context manager.

    ``with P(...) as p`` gives ``p`` itself (already usable: publishers start in their
    constructor) and calls :meth:`close` on the way out, also when the block raises.
    """

    @abstractmethod
    def publish(self, msg: dict[str, Any]) -> None:
        """Send or write one measurement message."""

    @abstractmethod
    def close(self) -> None:
        """Release the stream, socket, server or file."""

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
