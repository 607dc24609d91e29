"""The cup model (targets/cup_rim/model.py, teach.py): ``cup-rim:R`` as a constraint,
the plausible radii, a cup learnt on a track and held, a new cup, the cup file, and
``stereodist teach cup``, against the simulator's exact truth.

Scenes: the ray-cast cup (sim/cup.py) of 40 mm and of 38 mm outer radius (3.5 mm
wall), JPEG q80, on the seed rig; the simulator source's animated scene (two red 8 mm
discs, no cup). Renders are cached per module; sensor noise (2 DN) is drawn per pair
on one render (``bench.drinking.noisy``).
"""

from __future__ import annotations

import functools
import json

import cv2
import pytest

from stereodist.bench.drinking import noisy
from stereodist.errors import InputError
from stereodist.geometry.sparse_stereo import SparseStereo
from stereodist.sim import Effects, render_pair, seed_rig
from stereodist.sim.cup import Cup, cup_pose, rim_truth
from stereodist.targets.base import DEGRADED, INVALID
from stereodist.targets.cup_rim import CupRimTarget
from stereodist.targets.cup_rim.model import (
    LEARN_PAIRS,
    CupFileError,
    CupModel,
    load_cup_model,
    write_cup_model,
)
from stereodist.targets.cup_rim.params import FIRST_SIGHT

BASE, AXIS = (0.0, 80.0, 150.0), (0.0, -1.0, -0.6)


@functools.lru_cache(maxsize=1)
def _stereo() -> SparseStereo:
    return SparseStereo(seed_rig())


@functools.cache
def _cup(radius: float, base=BASE, axis=AXIS):
    scene = [(Cup(radius_mm=radius), cup_pose(base, axis))]
    pair = render_pair(seed_rig(), scene, effects=Effects(noise_sigma_dn=0.0, jpeg_quality=80))
    t = rim_truth(seed_rig(), scene)
    return pair, (t.centre_L, t.normal_L, t.radius_mm)


def _locate(target, pair, seed=0):
    [obs] = target.locate(
        noisy(pair.left, 2.0, 2 * seed), noisy(pair.right, 2.0, 2 * seed + 1), _stereo()
    )
    return obs


class TestGivenRadius:
    @pytest.mark.parametrize("spec", ["30", "45"])
    def test_a_wrong_radius_is_refused_not_absorbed(self, spec):
        """A 38 mm cup with ``cup-rim:30`` or ``:45``: no circle, INVALID with a reason
        that names both radii, on a whole-image search and on every later pair (the
        fit is never pulled to R: its inner edge, 34.5 mm, is not taken for a 30 mm
        rim either)."""
        pair, _truth = _cup(38.0)
        t = CupRimTarget.from_spec(spec)
        for k in range(2):
            obs = _locate(t, pair, k)
            assert obs.circle is None, obs.extra
            [(state, why)] = obs.flags
            assert state == INVALID and why.startswith("rim:")
            assert "38.0 mm" in why and f"cup-rim:{spec}" in why, why

    def test_the_right_radius_is_honoured(self):
        """``cup-rim:38`` on the 38 mm cup: VALID, the radius within 0.1 mm of the
        truth, and the prior (±0.5 mm) narrows the radius' σ below the free fit's."""
        pair, truth = _cup(38.0)
        given = _locate(CupRimTarget.from_spec("38"), pair)
        free = _locate(CupRimTarget(), pair)
        # (a whole-image search's circle: first sight, DEGRADED on its own pair)
        assert given.flags == free.flags == [(DEGRADED, FIRST_SIGHT)], (given.flags, free.flags)
        assert abs(given.circle.radius - truth[2]) < 0.1
        assert given.circle.cov[6, 6] < free.circle.cov[6, 6]
        assert given.extra["lip"] == "ring" and given.extra["cup"] == "spec"

    def test_a_radius_off_by_less_than_the_gate_is_this_cup(self):
        """A user's ruler: R 1 mm off (within the 1.5 mm gate) is still this cup, and
        the fit stays on the data (radius within 0.15 mm of the truth, not of R)."""
        pair, truth = _cup(38.0)
        obs = _locate(CupRimTarget(39.0), pair)
        assert obs.flags == [(DEGRADED, FIRST_SIGHT)], obs.flags
        assert abs(obs.circle.radius - truth[2]) < 0.15


def test_the_simulators_red_discs_are_never_a_cup():
    """The simulator source (two red 8 mm discs, no cup): with ``cup-rim`` and with
    ``cup-rim:40``, no pair gives a circle or a VALID reading; the reason says why."""
    from stereodist.sim.animated import render_frame
    from stereodist.sources.sim import SimSource

    src = SimSource(n_frames=12)
    st = SparseStereo(src.rig)
    targets = (CupRimTarget(), CupRimTarget(40.0))
    for i in (0, 6, 11):
        left, right, _ = render_frame(src.job(i))
        for t in targets:
            [obs] = t.locate(left, right, st)
            assert obs.circle is None and obs.flags and obs.flags[0][0] == INVALID
            assert obs.flags[0][1].startswith("rim:"), obs.flags


class TestLearnt:
    def test_learnt_then_held_then_a_new_cup(self):
        """Without R: after LEARN_PAIRS confident pairs the cup is learnt (radius
        within 0.1 mm, wall within 0.3 mm of the truth's 3.5); while tracking, the
        38 mm cup in its place is refused (not this cup); the whole-image search that
        follows takes it as a new cup (the model dropped, learnt again: no drift)."""
        pair, truth = _cup(40.0)
        t = CupRimTarget()
        for k in range(LEARN_PAIRS + 1):  # (the first: first sight, flagged, not learnt)
            obs = _locate(t, pair, k)
            assert obs.flags == ([(DEGRADED, FIRST_SIGHT)] if k == 0 else []), obs.flags
        m = t.model
        assert m is not None and m.source == "learnt"
        assert abs(m.radius_mm - truth[2]) < 0.1 and abs(m.wall_mm - 3.5) < 0.3
        other, truth2 = _cup(38.0)
        obs = _locate(t, other, 50)
        assert obs.circle is None and obs.flags[0][0] == INVALID
        assert "not this cup" in obs.flags[0][1], obs.flags
        obs = _locate(t, other, 51)  # a full search: a new cup
        assert obs.extra["search"] == "full" and t.model is None
        assert abs(obs.circle.radius - truth2[2]) < 0.1


class TestCupFile:
    def test_round_trip(self, tmp_path):
        m = CupModel(38.2, 0.06, wall_mm=3.4, wall_sigma_mm=0.1, rim_dn=(220.0, 205.0))
        write_cup_model(m, tmp_path / "cup.json")
        d = json.loads((tmp_path / "cup.json").read_text())
        assert d["schema"] == "stereodist.cup/1" and d["units"] == "mm"
        back = load_cup_model(tmp_path / "cup.json")
        assert (back.radius_mm, back.radius_sigma_mm, back.wall_mm) == (38.2, 0.06, 3.4)
        assert back.source == "file"
        t = CupRimTarget.from_spec(str(tmp_path / "cup.json"))
        assert t.radius_mm == 38.2 and t.model.wall_mm == 3.4

    @pytest.mark.parametrize(
        ("text", "problem"),
        [
            (None, "cannot read"),
            ("{", "not JSON"),
            ('{"schema": "stereodist.taught_point/1"}', "not a cup file"),
            ('{"schema": "stereodist.cup/1", "radius_mm": "big"}', "'radius_mm'"),
            ('{"schema": "stereodist.cup/1", "radius_mm": 1e6, "radius_sigma_mm": 1}', "2-200"),
            ('{"schema": "stereodist.cup/1", "units": "m", "radius_mm": 0.04}', "units"),
        ],
    )
    def test_bad_files_name_the_file_and_the_problem(self, tmp_path, text, problem):
        p = tmp_path / "cup.json"
        if text is not None:
            p.write_text(text)
        with pytest.raises(CupFileError) as exc:
            CupRimTarget.from_spec(str(p))
        msg = str(exc.value)
        assert "\n" not in msg and str(p) in msg and problem in msg, msg

    @pytest.mark.parametrize("arg", ["abc", "-3", "0", "1e4", "nan", "cup.yaml"])
    def test_bad_specs(self, arg):
        with pytest.raises(InputError, match="cup-rim"):
            CupRimTarget.from_spec(arg)


# ----------------------------------------------------------------------- teach cup
def _write_video(root, pairs):
    root.mkdir()
    w, h = seed_rig().left.image_size
    ws = [
        cv2.VideoWriter(str(root / f"{s}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (w, h))
        for s in ("left", "right")
    ]
    for vw in ws:
        vw.set(cv2.VIDEOWRITER_PROP_QUALITY, 95.0)
    for left, right in pairs:
        ws[0].write(left if left.ndim == 3 else cv2.cvtColor(left, cv2.COLOR_GRAY2BGR))
        ws[1].write(right if right.ndim == 3 else cv2.cvtColor(right, cv2.COLOR_GRAY2BGR))
    for vw in ws:
        vw.release()


def _teach(root, sub, out):
    from stereodist.cli.main import main

    return main(
        [
            "teach",
            "cup",
            "--calib",
            str(root / "rig.yaml"),
            "--source",
            f"video:{root / sub / 'left.avi'},{root / sub / 'right.avi'}",
            "--out",
            str(out),
            "--seconds",
            "1",
        ]
    )


def test_teach_cup_writes_the_cup_and_refuses_no_cup(tmp_path, capsys):
    """``stereodist teach cup`` on 14 MJPG pairs of the 38 mm cup standing still (fresh
    2 DN noise per pair): the file's radius within 0.1 mm of the truth, its σ ≤ 0.2 mm,
    the wall within 0.3 mm of 3.5, and ``cup-rim:cup.json`` then refuses the 40 mm cup;
    on pairs without a cup: exit 1, one line on stderr, nothing written."""
    from stereodist.rigio.opencv import write_rig

    write_rig(seed_rig(), tmp_path / "rig.yaml")
    pair, truth = _cup(38.0)
    _write_video(
        tmp_path / "cup",
        [(noisy(pair.left, 2.0, 2 * k), noisy(pair.right, 2.0, 2 * k + 1)) for k in range(14)],
    )
    empty = render_pair(seed_rig(), [], effects=Effects())
    _write_video(tmp_path / "empty", [(empty.left, empty.right)] * 12)
    out = tmp_path / "cup.json"
    assert _teach(tmp_path, "cup", out) == 0
    err = capsys.readouterr().err.strip()
    assert err.startswith("stereodist teach: cup rim radius") and "cup.json" in err, err
    m = load_cup_model(out)
    assert abs(m.radius_mm - truth[2]) < 0.1 and m.radius_sigma_mm <= 0.2
    assert abs(m.wall_mm - 3.5) < 0.3
    other, _ = _cup(40.0)
    obs = _locate(CupRimTarget.from_spec(str(out)), other)
    assert obs.circle is None and "taught cup" in obs.flags[0][1], obs.flags
    out2 = tmp_path / "none.json"
    assert _teach(tmp_path, "empty", out2) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nothing written" in err, err
    assert not out2.exists()
