"""sim/knock.py: knock/creep/jaw faults, against the exact geometry of a turned camera."""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.errors import InputError
from stereodist.sim import seed_rig
from stereodist.sim.animated import AnimatedScene, FrameJob, parse_faults
from stereodist.sim.knock import Knock, knock_angles_deg, knocked_rig, parse_knock


def test_parse_knock_creep_jaw():
    k = parse_knock("knock:right:yaw=0.3:pitch=-0.1:frame=20")
    assert (k.kind, k.side, k.yaw, k.pitch, k.roll, k.start) == ("knock", "right", 0.3, -0.1, 0, 20)
    c = parse_knock("creep:right:yaw_deg_s=0.05")
    assert (c.kind, c.yaw, c.start) == ("creep", 0.05, 0)
    j = parse_knock("jaw:mm=4:frame=10:frames=3")
    assert (j.kind, j.jaw_mm, j.start, j.ramp_frames) == ("jaw", 4.0, 10, 3)
    # the knock kinds go through the animated scene's fault list with the others
    fl = parse_faults("freeze:left:3-4+knock:right:roll=0.2:frame=5")
    assert [f.kind for f in fl] == ["freeze", "knock"]


@pytest.mark.parametrize(
    "text",
    [
        "knock:left:yaw=0.3:frame=2",
        "knock:right:yaw=0.3",
        "knock:right:yaw=x:frame=1",
        "creep:right:speed=3",
        "jaw:frame=3",
    ],
)
def test_parse_knock_refuses(text):
    with pytest.raises(InputError):
        parse_knock(text)


def test_knocked_rig_turns_the_right_camera_about_its_centre():
    rig = seed_rig()
    k = Knock("knock", start=5, yaw=0.5)
    assert knocked_rig(rig, [k], index=4, fps=30.0) is rig  # before the knock
    bent = knocked_rig(rig, [k], index=5, fps=30.0)
    # the right camera's centre in L is unchanged (exact up to rounding)
    np.testing.assert_allclose(-bent.R.T @ bent.T, -rig.R.T @ rig.T, atol=1e-12)
    # the relative rotation is 0.5° about the right camera's y axis
    dR = bent.R @ rig.R.T
    angle = np.degrees(np.arccos((np.trace(dR) - 1) / 2))
    assert angle == pytest.approx(0.5, abs=1e-9)
    # Rodrigues axis: [dR32 - dR23, dR13 - dR31, dR21 - dR12]; here (0, +1, 0)
    axis = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
    np.testing.assert_allclose(axis / np.linalg.norm(axis), [0, 1, 0], atol=1e-9)


def test_creep_grows_linearly_with_time():
    c = Knock("creep", start=30, yaw=0.06)  # 0.06°/s from frame 30
    assert knock_angles_deg([c], index=30, fps=30.0)[1] == 0.0
    # 60 frames at 30 fps = 2 s later: 0.12°
    assert knock_angles_deg([c], index=90, fps=30.0)[1] == pytest.approx(0.12, abs=1e-12)


def test_jaw_moves_the_goal_not_the_rig():
    job = FrameJob(
        AnimatedScene(), seed_rig(), 12, 30.0, None, 0, parse_faults("jaw:mm=4:frame=10:frames=2")
    )
    assert job.render_rig is job.rig
    # frame 12 is past the 2-frame ramp: the full 4 mm, downwards (+y in L)
    assert job.render_scene.goal_mm[1] - job.scene.goal_mm[1] == pytest.approx(4.0)
