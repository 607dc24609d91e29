"""Calibration: board detection, the stereo solve, outliers, uncertainty.

Detection and solve live in :mod:`stereodist.calib.detect` and
:mod:`stereodist.calib.solve`; view quality, selection, patterns and reports in
``quality``, ``select``, ``pattern``, ``report``.
"""

from stereodist.calib.detect import Detection, detect_board
from stereodist.calib.solve import (
    CalibrationResult,
    SolveOptions,
    calibrate_files,
    calibrate_images,
)

__all__ = [
    "CalibrationResult",
    "Detection",
    "SolveOptions",
    "calibrate_files",
    "calibrate_images",
    "detect_board",
]
