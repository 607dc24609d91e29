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
    from stereodist.sim.drinking import DrinkingScene
    from stereodist.targets.fixed import FixedTarget

    st, start, _ = scene
    truth = start[0][2]
    m = np.array(truth["mouth"]["xyz_mm"])
    # the face's outward normal at the mouth (toward the rig), from the scene's surface
    face = DrinkingScene().face
    _, n = face.shade(face.lip_points()["mouth"][None], np.zeros(1, np.int64))
    n = np.array(truth["head_pose"]["R"]) @ n[0]
    n = -n / np.linalg.norm(n) if n @ m > 0 else n / np.linalg.norm(n)
    # the right point, and the point a teaching disc gives (its card 1 mm in front of
    # the lips): neither is flagged
    for name, p in {"at the lips": m, "the disc's card": m + 1.0 * n}.items():
        good = FixedTarget.from_spec(f"{p[0]},{p[1]},{p[2]},sigma=0.3,check=face")
        res = _run(good, start, st)
        states = [o.extra["check"]["state"] for _, o in res]
        assert "agree" in states and "disagree" not in states, (name, states)
        assert not any(f[1].startswith("mouth:") for _, o in res for f in o.flags)
    # the helmet slipped 10 mm: sideways (across the line of sight, the face's σ there
    # ~3 mm at this 56-63° view), down-forward and up-back (along the receding face:
    # σ ~5.5 mm along the difference, but outside the ± ellipsoid, which is thin across
    # the face), along the mouth's line of sight (inside the ellipsoid; 10 mm behind
    # or in front of the lips' stereo depth along the taught point's ray), and 10 mm
    # along the camera's axis away from the rig (4.3-5.2 mm behind the lips along the
    # ray, σ 1.4-1.5 mm: the lips' depth σ 1.1 mm, no card's relief behind them; on
    # main 9b25748's σ of 3.0-3.4 mm it was never caught), caught on the first pair.
    # Toward the rig along the camera's axis 15 mm is caught (outside the ellipsoid:
    # Mahalanobis 4.2-4.6; 13 mm on 4 of the first second's 15 pairs, 14 mm on 12);
    # 10 mm is not, and cannot be at this view without the lips record (the test below;
    # with it: test_with_a_lips_record_every_slip_is_caught_within_1_s)
    los = m / np.linalg.norm(m)
    firsts = {}
    for name, dv in {
        "+x": (10.0, 0.0, 0.0),
        "-x": (-10.0, 0.0, 0.0),
        "down-forward": (0.0, 7.07, 7.07),
        "up-back": (0.0, -7.07, -7.07),
        "behind, on the line of sight": tuple(10.0 * los),
        "in front, on the line of sight": tuple(-10.0 * los),
        "away from the rig along the camera's axis": (0.0, 0.0, 10.0),
        "15 mm toward the rig along the camera's axis": (0.0, 0.0, -15.0),
    }.items():
        off = m + np.array(dv)
        slipped = FixedTarget.from_spec(f"{off[0]},{off[1]},{off[2]},sigma=0.3,check=face")
        res = _run(slipped, start, st)
        caught = [t["t_left_s"] for t, o in res if o.extra["check"]["state"] == "disagree"]
        assert caught and caught[0] <= 1.0, (name, [o.extra["check"] for _, o in res])
        firsts[name] = next(o for t, o in res if t["t_left_s"] == caught[0])
    first = firsts["+x"]
    assert any("the face landmarks put the mouth" in r for _, r in first.flags)
    # (10 mm along the line of sight is now outside the ellipsoid too, thinner along it
    # with the lips' depth σ of 1.1 mm; along the camera's axis it is not: Mahalanobis
    # 2.1-2.7, the line-of-sight test alone catches it)
    behind = firsts["away from the rig along the camera's axis"]
    assert any("behind the lips along its line of sight" in r for _, r in behind.flags)
    # the share of pairs where the check could speak is in every message
    share = res[-1][1].extra["check"]["available_share"]
    assert 0.5 <= share <= 1.0 and res[-1][1].extra["check"]["pairs"] == len(start)
    assert set(first.message) == {"mouth_open_mm", "mouth_open_sigma_mm", "mouth_state"}


def test_a_10_mm_slip_toward_the_rig_is_where_a_correct_disc_can_be(scene):
    """Why check=face cannot honestly catch (0, 0, -10) at this view (docs/mouth.md,
    "Slips caught"): the camera's axis is ~73° from the face's normal at the mouth, so
    the slip moves the taught point only 2.9-3.0 mm off the lips along the normal (9.5
    mm along the face, where the landmarks' ± is ~4-5 mm). A correct teaching disc sits
    up to 1 mm in front of the lips (its card); what tells a point off the lips is the
    lips' depth along the ray (the reading's σ, 1.0-1.1 mm, 0.6 mm of it along the
    normal at this 55° ray) and the taught point's own 0.3 mm. 3 of that noise past the
    card reaches beyond the slip on every pair, even with the scene's exact normal (the
    check's estimated one is 2.6-5.7° off here, and its tilt σ adds 1.4-1.6 mm along the
    ray): no 3σ check separates the slip from a correct disc. Its exact offset along
    its ray is 5.3 mm in front of the lips' surface; the card's 1 mm along the normal is
    1.7 mm along it."""
    from stereodist.sim.drinking import DrinkingScene
    from stereodist.targets.face_mouth import FaceMouthTarget

    st, start, _ = scene
    face = DrinkingScene().face
    m_face = face.lip_points()["mouth"]
    t = FaceMouthTarget()
    seen = 0
    for left, right, truth in start:
        o = t.locate(left, right, st)[0]
        if o.flags or o.xyz_mm is None:
            continue
        seen += 1
        m = np.array(truth["mouth"]["xyz_mm"])
        R, t_mm = (np.array(truth["head_pose"][k]) for k in ("R", "t_mm"))
        n = R @ face.shade(m_face[None], np.zeros(1, np.int64))[1][0]
        n = -n / np.linalg.norm(n) if n @ m > 0 else n / np.linalg.norm(n)
        slip = m + np.array([0.0, 0.0, -10.0])
        u = slip / np.linalg.norm(slip)
        cos = float(n @ -u)
        assert 0.55 < cos < 0.6  # the slip's ray 54-56° from the face's normal
        along_n = float(n @ (slip - m))
        assert 2.8 < along_n < 3.1
        # the slip's exact offset from the face's surface along its own ray
        s_hit = face.intersect(R.T @ -t_mm, (R.T @ u)[None])[0][0]
        assert -5.5 < np.linalg.norm(slip) - s_hit < -5.2
        noise_n = np.hypot(o.extra["lip_depth_sigma_mm"] * cos, 0.3)
        assert along_n < 1.0 + 3.0 * noise_n, (along_n, noise_n)
    assert seen >= 6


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
    # (where the lips are seen past the rim the check speaks, and agrees with the
    # taught mouth: since the landmark model's run is reused on a still face
    # (face_track), all five hold pairs are read within 2.2 mm of the mouth; before,
    # the model's jitter under the rim hid the lips on one pair, the "unavailable"
    # this test waited for, and read another 5.3 mm off)
    assert "disagree" not in states, states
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
    assert out[-1].extra["check"]["available_share"] < 1.0
    late = [any("face check unavailable for" in x for _, x in o.flags) for o in out]
    assert late == [False, False, False, True]  # 0, 0.1, 0.2 s: not yet; 0.3 s: said
    assert out[-1].message["mouth_state"] is None  # unknown, not guessed


def test_the_lips_depth_sigma_is_honest_and_small(scene):
    """The σ of the lips' depth at the mouth (``extra["lip_depth_sigma_mm"]``, what
    check=face's line-of-sight test uses) against the scene's exact face surface on
    the reading's ray: the error within 2σ on every pair, and σ at most 1.5 mm at this
    56-63° view (slope 0.55-0.66 px/px; the depth itself is 0.0-0.4 mm off). On main
    9b25748 σ was 2.4-2.6 mm (2.5 x the slope), which kept a slip along the camera's
    axis inside it."""
    from stereodist.bench.face_generator import lip_depth_error
    from stereodist.sim.drinking import DrinkingScene
    from stereodist.targets.face_mouth import FaceMouthTarget

    st, start, _ = scene
    face = DrinkingScene().face
    t = FaceMouthTarget()
    got = []
    for left, right, truth in start:
        o = t.locate(left, right, st)[0]
        if o.flags or o.xyz_mm is None:
            continue
        pose = (np.array(truth["head_pose"]["R"]), np.array(truth["head_pose"]["t_mm"]))
        dz = lip_depth_error(st, face, pose, o.xyz_mm)
        assert dz is not None
        got.append((dz, o.extra["lip_depth_sigma_mm"]))
    assert len(got) >= 6, got
    assert all(abs(dz) <= 2 * s for dz, s in got), got
    assert all(s <= 1.5 for _, s in got), got


@pytest.fixture(scope="module")
def record(scene):
    """The mouth taught as 'teach mouth' does on the simulator's teaching sequence: the
    disc's centre (1 mm in front of the lips, the head at rest) and the lips record of
    6 pairs after the disc is taken away (bench.face_slips.teach_record)."""
    from stereodist.bench.face_slips import teach_record

    st = scene[0]
    return teach_record(st.rig, lips_pairs=6)


def test_with_a_lips_record_every_slip_is_caught_within_1_s(scene, record):
    """With the record the taught file's check=face compares the live lips with where
    they were at teaching time, in 3D: (0, 0, -10), which the along-normal check misses
    on every pair here (test above), is caught on the first pair, as are the other
    slips; the un-slipped point (moved with the head, which moves against the rig) is
    not flagged, neither over the approach's first half second nor with the rim at the
    lower lip (the hold). (Over the whole 70-pair approach: docs/mouth.md, "The lips
    record", python -m stereodist.bench.face_slips.)"""
    from stereodist.bench.face_slips import SLIPS, slip_offset, taught_at
    from stereodist.targets.face_mouth import FaceMouthTarget
    from stereodist.targets.fixed import cross_check

    st, start, hold = scene
    rec, taught = record
    assert rec.pairs_used >= 5 and rec.spread_mm < 0.6
    face = FaceMouthTarget()
    names = [k for k in SLIPS if k in {"un-slipped", "-10 z", "+10 z"} or " x" in k or " y" in k]
    names += [k for k in SLIPS if "line of sight" in k]
    caught: dict[str, list[float]] = {k: [] for k in names}
    without: list[str] = []
    spoke = 0
    for left, right, truth in start:
        o = face.locate(left, right, st)[0]
        base = taught_at(taught, truth["head_pose"])
        m = np.array(truth["mouth"]["xyz_mm"])
        for k in names:
            v = cross_check(base + slip_offset(SLIPS[k], m), 0.09 * np.eye(3), o, record=rec)
            if v.summary["state"] == "disagree":
                caught[k].append(truth["t_left_s"])
            if k == "-10 z":
                spoke += v.summary["state"] != "unavailable"
                w = cross_check(base + slip_offset(SLIPS[k], m), 0.09 * np.eye(3), o)
                without.append(w.summary["state"])
                assert v.summary["state"] == "unavailable" or v.summary["test"] == "lips record"
    assert spoke >= 6
    assert caught["un-slipped"] == []
    for k in names[1:]:
        assert caught[k] and caught[k][0] <= 1.0, (k, caught[k])
    assert len(caught["-10 z"]) == spoke  # on every pair it could speak
    assert "disagree" not in without  # the along-normal check alone: never
    # the rim at the lower lip: the check may not speak, but never alarms
    face = FaceMouthTarget()
    for left, right, truth in hold:
        o = face.locate(left, right, st)[0]
        base = taught_at(taught, truth["head_pose"])
        v = cross_check(base, 0.09 * np.eye(3), o, record=rec)
        assert v.summary["state"] != "disagree", v.summary


def test_a_taught_file_with_the_record_flags_the_slip(scene, record, tmp_path):
    """End to end: a taught file with the record, 10 mm toward the rig (the helmet
    slipped), read by fixed:FILE,check=face: DEGRADED with the record's reason, and
    extra["check"]["test"] says which check ran."""
    from stereodist.bench.face_slips import taught_at
    from stereodist.targets.fixed import FixedTarget, TaughtPoint, write_taught_point

    st, start, _ = scene
    rec, taught = record
    # (the scene's head is not at rest at t = 0: the taught point as the head carries it)
    at = taught_at(taught, start[0][2]["head_pose"])
    p = write_taught_point(
        TaughtPoint(at + np.array([0.0, 0.0, -10.0]), 0.01 * np.eye(3), lips=rec),
        tmp_path / "mouth.json",
    )
    t = FixedTarget.from_spec(f"{p},check=face")
    res = _run(t, start[:4], st)
    checks = [o.extra["check"] for _, o in res]
    assert all(c["test"] == "lips record" for c in checks if c["state"] != "unavailable")
    assert any(c["state"] == "disagree" for c in checks), checks
    flagged = next(o for _, o in res if o.extra["check"]["state"] == "disagree")
    assert any("when the mouth was taught" in r for _, r in flagged.flags)
