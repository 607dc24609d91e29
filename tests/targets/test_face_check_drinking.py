"""``fixed:...,check=face`` on the simulator's drinking scene (issue 18): a taught point
10 mm off is caught within 1 s while the lips are visible, and the check says when it
cannot see (the cup at the lips): the share of pairs it could speak in ``extra``, and
``face check unavailable for N s`` once that lasted ``check_timeout``.

Renders 8 pairs of the approach's first half second and 5 of the hold (the rim at the
lower lip) at 15 fps, ~1 s each; needs the face models.
"""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.models import MODELS, check_file, models_dir

pytestmark = pytest.mark.skipif(
    any(check_file(models_dir() / m.name, m) is not None for m in MODELS.values()),
    reason=f"face models not installed in {models_dir()}: run 'stereodist models install'",
)

FPS = 15.0


@pytest.fixture(scope="module")
def scene():
    from stereodist.geometry.sparse_stereo import SparseStereo
    from stereodist.sim import seed_rig
    from stereodist.sim.drinking import drinking_jobs, render_drinking

    rig = seed_rig()
    jobs = drinking_jobs(70, fps=FPS)
    start = list(render_drinking(jobs[:8], workers=1))
    # the hold: the rim at the lips from t = 4.0 s (approach_s) for 1.5 s
    hold = list(render_drinking(jobs[61:66], workers=1))
    return SparseStereo(rig), start, hold


def _run(target, frames, st):
    out = []
    for left, right, truth in frames:
        target.observe_time(truth["t_left_s"])
        out.append((truth, target.locate(left, right, st)[0]))
    return out


def test_a_taught_point_10_mm_off_is_caught_within_1_s(scene):
    from stereodist.targets.fixed import FixedTarget

    st, start, _ = scene
    m = np.array(start[0][2]["mouth"]["xyz_mm"])
    good = FixedTarget.from_spec(f"{m[0]},{m[1]},{m[2]},sigma=0.3,check=face")
    res = _run(good, start, st)
    states = [o.extra["check"]["state"] for _, o in res]
    assert "agree" in states and "disagree" not in states, states
    assert not any(f[1].startswith("mouth:") for _, o in res for f in o.flags)
    # the helmet slipped 10 mm: sideways (across the line of sight, the face's σ there
    # ~3 mm at this 56-63° view), down-forward and up-back (along the receding face:
    # σ ~5.5 mm along the difference, but outside the ± ellipsoid, which is thin across
    # the face), caught on the first pair. Not caught: 10 mm along the camera's axis
    # (0, 0, ±10): Mahalanobis 2.2-2.4 < 3.76 (docs/mouth.md, Limitations)
    firsts = {}
    for name, dv in {
        "+x": (10.0, 0.0, 0.0),
        "-x": (-10.0, 0.0, 0.0),
        "down-forward": (0.0, 7.07, 7.07),
        "up-back": (0.0, -7.07, -7.07),
    }.items():
        off = m + np.array(dv)
        slipped = FixedTarget.from_spec(f"{off[0]},{off[1]},{off[2]},sigma=0.3,check=face")
        res = _run(slipped, start, st)
        caught = [t["t_left_s"] for t, o in res if o.extra["check"]["state"] == "disagree"]
        assert caught and caught[0] <= 1.0, (name, [o.extra["check"] for _, o in res])
        firsts[name] = next(o for t, o in res if t["t_left_s"] == caught[0])
    first = firsts["+x"]
    assert any("the face landmarks put the mouth" in r for _, r in first.flags)
    # the share of pairs where the check could speak is in every message
    share = res[-1][1].extra["check"]["available_share"]
    assert 0.5 <= share <= 1.0 and res[-1][1].extra["check"]["pairs"] == len(start)
    assert set(first.message) == {"mouth_open_mm", "mouth_open_sigma_mm", "mouth_state"}


def test_the_check_says_when_it_cannot_see(scene):
    """The cup at the lips (the drinking scene's hold): pairs where the face check
    cannot speak are said to be (``unavailable``, the running share below 1), the
    mouth's state is not "open" (the cup's dark inside is no opening); a hand
    over the mouth for longer than ``check_timeout`` is itself a reason."""
    from stereodist.sim.faces import make_face, occluder, render_face
    from stereodist.targets.fixed import FixedTarget

    st, _, hold = scene
    m = np.array(hold[0][2]["mouth"]["xyz_mm"])
    t = FixedTarget.from_spec(f"{m[0]},{m[1]},{m[2]},sigma=0.3,check=face")
    res = []
    for left, right, truth in hold:
        t.observe_time(truth["t_left_s"])
        res.append((truth, t.locate(left, right, st)[0], t.last_check.extra["gap_from"]))
    # the rim hides the lower lip, the cup's dark inside below it: the mouth's state is
    # unknown there, never "open" (it read ~33 mm open before the lower lip was looked
    # for below the opening)
    assert all(o.message["mouth_state"] != "open" for _, o, _ in res), [
        (o.message, g) for _, o, g in res
    ]
    assert sum(g is not None and g.startswith("lower lip not seen") for *_, g in res) >= 2
    res = [r[:2] for r in res]
    states = [o.extra["check"]["state"] for _, o in res]
    assert "unavailable" in states, states
    assert res[-1][1].extra["check"]["available_share"] < 1.0
    assert t.check_summary["pairs"] == len(hold)
    # a hand 20 mm in front of the lips on 4 pairs 0.1 s apart, check_timeout 0.25 s
    rig = st.rig
    face = make_face("astronaut")
    mouth = np.array([20.0, 10.0, 150.0])
    occ = occluder(rig, "hand", mouth, gap_mm=20.0)
    r = render_face(rig, face, mouth, occluders=(occ,), seed=3)
    h = FixedTarget.from_spec(
        f"{mouth[0]},{mouth[1]},{mouth[2]},sigma=0.3,check=face,check_timeout=0.25"
    )
    out = []
    for k in range(4):
        h.observe_time(0.1 * k)
        out.append(h.locate(r.left, r.right, st)[0])
    assert all(o.extra["check"]["state"] == "unavailable" for o in out)
    late = [any("face check unavailable for" in x for _, x in o.flags) for o in out]
    assert late == [False, False, False, True]  # 0, 0.1, 0.2 s: not yet; 0.3 s: said
    assert out[-1].message["mouth_state"] is None  # unknown, not guessed
