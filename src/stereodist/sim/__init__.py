"""The simulator: a virtual stereo rig like the seed's, planar scenes, exact truth.

Everything the rest of stereodist needs from the simulator is re-exported here
(the names agreed in ``notes/api.md``); see ``docs/simulator.md`` for the camera
model, the renderer and measured accuracy and speed.

SYNOPSIS
    >>> from stereodist.boards import Chessboard
    >>> from stereodist.sim import render_calibration_set, seed_rig
    >>> rig = seed_rig()
    >>> cs = render_calibration_set(rig, Chessboard(inner=(9, 6), square_mm=10.0), n=2, workers=1)
    >>> len(cs.pairs), cs.pairs[0].left.shape
    (2, (480, 640, 3))
"""

from stereodist.sim.calibration import CalibrationSet, calibration_poses, render_calibration_set
from stereodist.sim.cup import Cup, CupColours, RimTruth, cup_pose, rim_truth
from stereodist.sim.effects import Effects
from stereodist.sim.face import FaceSurface, face_pose
from stereodist.sim.render import ObjectTruth, RenderedPair, point_states, render_image, render_pair
from stereodist.sim.rigs import seed_rig
from stereodist.sim.scene import (
    CharucoTarget,
    ChessboardTarget,
    DiscSheet,
    Pose,
    TexturedPlane,
    UniformPlane,
    aruco_marker_plane,
    pose_facing,
    target_for_board,
)

__all__ = [
    "CalibrationSet",
    "CharucoTarget",
    "ChessboardTarget",
    "Cup",
    "CupColours",
    "DiscSheet",
    "Effects",
    "FaceSurface",
    "ObjectTruth",
    "Pose",
    "RenderedPair",
    "RimTruth",
    "TexturedPlane",
    "UniformPlane",
    "aruco_marker_plane",
    "calibration_poses",
    "cup_pose",
    "face_pose",
    "point_states",
    "pose_facing",
    "render_calibration_set",
    "render_image",
    "render_pair",
    "rim_truth",
    "seed_rig",
    "target_for_board",
]
