"""The exception hierarchy: one class per failure kind, so callers can react.

Library code raises these; only ``stereodist.cli`` turns them into a one-line
message and an exit code. Every message names the file, pair or parameter and
the problem.
"""

from __future__ import annotations


class StereodistError(Exception):
    """Base of every error stereodist raises on purpose."""


class InputError(StereodistError, ValueError):
    """Bad user input: a malformed argument, a missing file, inconsistent images."""


class UsageError(InputError):
    """A command-line argument that is malformed, or missing given the others
    (``--inner 9by6``, a ChArUco board without ``--marker-mm``): what argparse cannot
    check alone. The CLI reports it as argparse reports its own errors (exit 2)."""


class DataFileError(InputError):
    """A data file of stereodist (a taught point, a face surface, a cup) is missing, not
    JSON, of another schema or malformed: ``"<file>: <problem>"``. One subclass per kind
    of file (``TaughtPointFileError``, ``FaceSurfaceFileError``, ``CupFileError``);
    :func:`stereodist.fileio.read_json_object` raises them."""

    def __init__(self, path: object, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class RigFileError(StereodistError):
    """A rig/calibration file is missing, truncated, inconsistent or of an unknown version."""

    def __init__(self, path: object, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class BoardNotFoundError(StereodistError):
    """No calibration board could be detected where one was required."""


class CalibrationError(StereodistError):
    """Calibration cannot be computed or its result is unusable (too few pairs, ...)."""


class TargetError(StereodistError):
    """A measurement target could not be located or matched."""


class SourceError(StereodistError):
    """Base of capture-source failures."""


class SourceOpenError(SourceError):
    """A capture source cannot be opened (no device, no file, wrong format)."""


class StreamLostError(SourceError):
    """A capture source stopped delivering frames while it was open."""


class EndOfStreamError(SourceError):
    """A finite source (video, image sequence, recording) has no more frames."""
