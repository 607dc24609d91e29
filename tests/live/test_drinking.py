"""Issue 8 "Done when", end to end: ``stereodist live --targets cup-rim,fixed:X,Y,Z``
on the simulator's drinking sequences, through the real ``video:`` source.

Data (rendered once per session, shared by xdist workers, ~50 s CPU):

- the rig: calibrated by stereodist's own calibration code (``calib.solve.
  calibrate_images``, then Bouguet rectification) from 20 rendered chessboard pairs of
  the seed rig; the drinking videos are rendered with the *true* rig, so every
  calibration error is in the measurement, as on a real rig;
- ``clean``: the 4 s approach at 15 fps (61 pairs, t = 0 .. 4 s: the true rim-to-mouth
  distance goes 81.5 mm -> 2.9 mm), written as MJPG videos (quality 95) by
  ``sim.drinking.write_drinking``, **head motion off**
  (``DrinkingScene(head_motion_mm=(0, 0, 0), head_motion_deg=(0, 0, 0))``): the taught
  ``fixed:`` point is then exactly the true mouth, so the 0.5 mm check measures the
  cup rim + pipeline, not the head's own motion (with it on, the true mouth moves up to
  2.9 mm from where it was taught, which no fixed point can know);
- ``faults``: the same approach with the head moving (the default scene) and the
  issue's three faults: a hand hiding ~75 % of the rim in the left view (pairs 3-8),
  the cup leaving the right view (12-27; wholly outside it on some of those pairs), a
  dropped right frame (39: from there on every pair pairs a left image with the next
  right one). Its readings are compared with ``distance_rest_mm`` (the rim to the
  *taught* point, which is what ``fixed:`` measures), because the head moves here.

The taught point is ``truth.json``'s ``mouth_rest_mm`` (what ``teach mouth`` gives to
within 0.2 mm: tests/cli/test_teach.py).

Every option is the default (Kalman filter on, every pair of the files measured; a
file replay has no wall-clock watchdog deadline, ``Source.has_deadline``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.live.conftest import _render_once, _session_root

FPS = 15.0
CLEAN_FRAMES = 61  # t = 0 .. 4.0 s: the whole approach, 80 mm from the lips to contact
FAULT_FRAMES = 44
HAND = (3, 9)  # hand:left:3-9
LEAVE = (12, 28)  # leave:right:12-28
DROP = 39  # drop:right:39 (11 pairs after the cup is back: recovering, a filter restart, settling, then VALID)
FAULTS = f"hand:left:{HAND[0]}-{HAND[1]}+leave:right:{LEAVE[0]}-{LEAVE[1]}+drop:right:{DROP}"
CALIB_PAIRS = 20


def _render(root: Path) -> None:
    from stereodist.boards import Chessboard
    from stereodist.calib.solve import calibrate_images
    from stereodist.experiments.seed import attach_rectification
    from stereodist.sim import render_calibration_set, seed_rig
    from stereodist.sim.drinking import DrinkingScene, write_drinking

    rig_true = seed_rig()
    board = Chessboard(inner=(9, 6), square_mm=10.0)
    cs = render_calibration_set(rig_true, board, n=CALIB_PAIRS, seed=0, workers=2)
    res = calibrate_images([(p.left, p.right) for p in cs.pairs], board, workers=2)
    attach_rectification(res.rig).save(root / "rig.yaml")
    still = DrinkingScene(head_motion_mm=(0, 0, 0), head_motion_deg=(0, 0, 0))
    write_drinking(root / "clean", CLEAN_FRAMES, scene=still, rig=rig_true, fps=FPS, workers=2)
    write_drinking(root / "faults", FAULT_FRAMES, rig=rig_true, fps=FPS, faults=FAULTS, workers=2)


@pytest.fixture(scope="session")
def drinking_root(tmp_path_factory) -> Path:
    root = _session_root(tmp_path_factory) / "live_drinking"
    return _render_once(root, lambda: _render(root))


def _live(root: Path, name: str, out: Path) -> tuple[dict, dict[int, dict]]:
    """Run ``stereodist live`` in-process on ``root/name``; (truth, {pair: message})."""
    from stereodist.cli.main import main

    d = root / name
    truth = json.loads((d / "truth.json").read_text())
    x, y, z = truth["mouth_rest_mm"]
    rc = main(
        [
            "live",
            "--source",
            f"video:{d / 'left.avi'},{d / 'right.avi'}",
            "--calib",
            str(root / "rig.yaml"),
            "--targets",
            f"cup-rim,fixed:{x:.4f},{y:.4f},{z:.4f}",
            "--json-lines",
            str(out),
            "--quiet",
        ]
    )
    assert rc == 0
    msgs = [json.loads(line) for line in out.read_text().splitlines()]
    # one measured message per pair (the end-of-stream "stopped" message aside)
    measured = [m for m in msgs if not any(r.startswith("stopped") for r in m["reasons"])]
    by = {m["frame"]: m for m in measured}
    assert sorted(by) == list(range(truth["n_pairs"])), [m["frame"] for m in measured]
    return truth, by


@pytest.fixture(scope="module")
def clean_run(drinking_root, tmp_path_factory):
    return _live(drinking_root, "clean", tmp_path_factory.mktemp("drink") / "clean.jsonl")


@pytest.fixture(scope="module")
def fault_run(drinking_root, tmp_path_factory):
    return _live(drinking_root, "faults", tmp_path_factory.mktemp("drink") / "faults.jsonl")


def _errors(truth: dict, by: dict[int, dict], key: str):
    """(pair, |measured - truth[key]|, sigma) of every VALID reading."""
    out = []
    for k, m in sorted(by.items()):
        if m["state"] == "VALID":
            out.append((k, abs(m["distance_mm"] - truth["frames"][k][key]), m["sigma_mm"]))
    return out


def test_clean_approach_within_half_a_millimetre(clean_run):
    """Every VALID reading from 80 mm to contact within 0.5 mm of the true distance
    (the issue's bound); VALID on >= 90 % of the pairs (the issue's share)."""
    truth, by = clean_run
    d = np.array([f["distance_mm"] for f in truth["frames"]])
    # the sequence really is the whole approach: 81.5 mm down to < 3 mm
    assert d[0] > 80.0 and d[-1] < 3.0 and np.all(np.diff(d) < 0)
    # head motion is off: the taught point is the true mouth
    assert np.allclose(d, [f["distance_rest_mm"] for f in truth["frames"]], atol=1e-9)
    errs = _errors(truth, by, "distance_mm")
    valid_share = len(errs) / len(by)
    bad = [(k, round(e, 3)) for k, e, _ in errs if e > 0.5]
    assert not bad, f"VALID readings off by > 0.5 mm: {bad}"
    assert valid_share >= 0.90, {k: m["reasons"] for k, m in by.items() if m["state"] != "VALID"}
    # the last VALID readings are near contact (the check covers 80 mm to 3 mm)
    valid_d = [truth["frames"][k]["distance_mm"] for k, _, _ in errs]
    assert max(valid_d) > 75.0 and min(valid_d) < 3.0


def _sigma_bound_violations(errs):
    """VALID readings off by more than max(3 sigma, 1 mm) (the issue: "no VALID
    reading anywhere is off by more than its 3 sigma or 1 mm")."""
    return [(k, round(e, 3), round(s, 3)) for k, e, s in errs if e > max(3 * s, 1.0)]


def test_no_valid_reading_beyond_its_sigma_anywhere(clean_run, fault_run):
    truth, by = clean_run
    errs = _errors(truth, by, "distance_mm")
    ft, fb = fault_run
    errs_f = _errors(ft, fb, "distance_rest_mm")
    assert errs and errs_f
    assert not _sigma_bound_violations(errs + errs_f)


def test_faults_give_no_valid_reading_off_by_half_a_millimetre(fault_run):
    """Hand over the rim, cup leaving one view, a dropped right frame: no VALID reading
    off by more than 0.5 mm from the rim-to-taught-point truth (the head moves here, so
    the comparison is with ``distance_rest_mm``; see the module docstring)."""
    truth, by = fault_run
    frames = truth["frames"]
    # the faults are really there: most of the rim hidden in the left view only
    for k in range(*HAND):
        assert frames[k]["rim"]["left"]["occluded"] > 0.6
        assert frames[k]["rim"]["right"]["visible"] > 0.95
    # a dropped right frame: from it on, the right image is one scene frame later
    assert all(f["right_index"] == f["left_index"] + 1 for f in frames[DROP : truth["n_pairs"]])
    errs = _errors(truth, by, "distance_rest_mm")
    bad = [(k, round(e, 3), frames[k]["faults"]) for k, e, _ in errs if e > 0.5]
    assert not bad, f"VALID readings off by > 0.5 mm: {bad}"
    # and the faults' pairs are not VALID-and-wrong because they are all VALID-less:
    # the clean pairs before the first fault are measured (the first: a whole-image
    # search's first sight, DEGRADED until the next pair, tracked, confirms it)
    from stereodist.targets.cup_rim.params import FIRST_SIGHT

    assert by[0]["state"] == "DEGRADED" and FIRST_SIGHT in by[0]["reasons"], by[0]["reasons"]
    assert all(by[k]["state"] == "VALID" for k in range(1, HAND[0]))


def test_cup_out_of_one_view_is_invalid_within_two_pairs(fault_run):
    truth, by = fault_run
    out = [k for k, f in enumerate(truth["frames"]) if f["cup_in_view"]["right"] == 0.0]
    assert out, "the leave fault never took the cup wholly out of the right view"
    # wholly out of the right view while the left view still sees part of the cup
    assert all(truth["frames"][k]["cup_in_view"]["left"] > 0.0 for k in out)
    k0 = out[0]
    first = next(k for k in range(LEAVE[0], k0 + 3) if by[k]["state"] == "INVALID")
    assert first <= k0 + 2
    for k in range(first, out[-1] + 1):
        assert by[k]["state"] == "INVALID" and by[k]["reasons"], (k, by[k]["reasons"])
        assert by[k]["distance_mm"] is None


def test_valid_again_when_the_cup_is_back(fault_run):
    """What a user expects: once the cup is back in both views (and before the dropped
    frame), the reading comes back (2 recovering pairs, then VALID)."""
    truth, by = fault_run
    back = [
        k
        for k in range(LEAVE[0], DROP)
        if min(truth["frames"][k]["cup_in_view"].values()) == 1.0
        and truth["frames"][k - 1]["cup_in_view"]["right"] < 1.0
    ]
    assert back, "the cup never came back into the right view before the drop"
    assert any(by[k]["state"] == "VALID" for k in range(back[0], DROP)), [
        (k, by[k]["state"], by[k]["reasons"][:1]) for k in range(back[0], DROP)
    ]
