"""Why a calibration pair was skipped or dropped: a typed kind plus the human text.

A :class:`Rejection` *is* its text (a ``str`` subclass, so JSON output, logs and
existing callers see the same words as before) and carries a :class:`RejectKind`
that code reads instead of matching prefixes (``report.verdict`` counts outliers by
kind, ``select`` groups skipped pairs by kind).

SYNOPSIS
    >>> r = Rejection(RejectKind.BLURRED, "blurred: edge width 6.7 px vs median 2.2 px")
    >>> r.kind.is_outlier, r.startswith("blurred")
    (True, True)
"""

from __future__ import annotations

from enum import StrEnum


class RejectKind(StrEnum):
    """The kinds of rejection (value = stable JSON name)."""

    NO_BOARD = "no_board"  # detection found no board in an image
    TOO_FEW_CORNERS = "too_few_corners"  # board found but too few corners / common corners
    INCOMPLETE = "incomplete"  # select: a chessboard view that misses corners
    SIZE_MISMATCH = "size_mismatch"  # images of a pair (or of the set) differ in size
    BLURRED = "blurred"  # edge width / sharpness far from the set's
    STEREO_INCONSISTENT = "stereo_inconsistent"  # pair's relative pose off the median
    DOES_NOT_FIT = "does_not_fit"  # per-pair stereo RMS a robust outlier
    OTHER = "other"

    @property
    def is_outlier(self) -> bool:
        """A pair that was detected but does not fit the rest (not a detection failure)."""
        return self in (RejectKind.BLURRED, RejectKind.STEREO_INCONSISTENT, RejectKind.DOES_NOT_FIT)


class Rejection(str):
    """A rejection reason: the text (this string) and its :class:`RejectKind` (``.kind``)."""

    kind: RejectKind

    def __new__(cls, kind: RejectKind, text: str) -> Rejection:
        obj = super().__new__(cls, text)
        obj.kind = RejectKind(kind)
        return obj

    def __reduce__(self) -> tuple[type[Rejection], tuple[RejectKind, str]]:
        # pickling across worker processes: rebuilt from its kind and text
        return (Rejection, (self.kind, str(self)))

    @property
    def text(self) -> str:
        return str(self)

    def to_dict(self) -> dict[str, str]:
        return {"kind": self.kind.value, "text": str(self)}


def kind_of(reason: str | None) -> RejectKind:
    """The kind of a reason: its own if it is a :class:`Rejection`, else OTHER."""
    if isinstance(reason, Rejection):
        return reason.kind
    return RejectKind.OTHER
