"""The taught fixed point: typed and file specs, the file format's errors, the cross-check."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stereodist.errors import InputError
from stereodist.targets.base import DEGRADED, Observation, build_targets, split_specs
from stereodist.targets.fixed import (
    SCHEMA,
    FixedTarget,
    TaughtPoint,
    TaughtPointFileError,
    cross_check,
    file_sha256,
    load_taught_point,
    write_taught_point,
)

COV = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.0], [0.0, 0.0, 0.25]])


def _point(**kw) -> TaughtPoint:
    return TaughtPoint(np.array([3.0, 52.5, 141.0]), COV, taught={"method": "test"}, **kw)


def test_typed_point_is_exact_unless_sigma_given():
    o = FixedTarget.from_spec("12.5,-30,80").locate(None, None, None)[0]
    assert o.image_free and o.in_both and o.kind == "fixed"
    assert o.xyz_mm.tolist() == [12.5, -30.0, 80.0]
    assert np.all(o.cov_mm == 0)
    o = FixedTarget.from_spec("1,2,3,sigma=2,name=lips").locate(None, None, None)[0]
    assert o.name == "lips"
    assert np.allclose(o.cov_mm, np.eye(3) * 4.0)


def test_spec_splitting_keeps_numbers_and_options_in_one_item():
    specs = split_specs("fixed:12.5,30,80,sigma=1")
    assert [(s.kind, s.arg) for s in specs] == [("fixed", "12.5,30,80,sigma=1")]
    # two fixed points make a distance (image free): |(3,4,0)| = 5
    a, b = build_targets("fixed:0,0,100,fixed:3,4,100")
    pa = a.locate(None, None, None)[0].xyz_mm
    pb = b.locate(None, None, None)[0].xyz_mm
    assert np.linalg.norm(pa - pb) == pytest.approx(5.0, abs=1e-12)


@pytest.mark.parametrize(
    "arg, words",
    [
        ("", "needs X,Y,Z"),
        ("1,2", "expected X,Y,Z"),
        ("1,2,x", "expected X,Y,Z"),
        ("1,2,3,4", "expected X,Y,Z"),
        ("1,2,nan", "finite"),
        ("1,2,3,sigma=-1", "sigma must be >= 0"),
        ("1,2,3,colour=red", "unknown option"),
        ("1,2,3,check=nose", "known: face"),
    ],
)
def test_bad_typed_specs_name_the_problem(arg, words):
    with pytest.raises(InputError, match=words):
        FixedTarget.from_spec(arg)


def test_file_round_trip_and_name(tmp_path):
    p = write_taught_point(_point(rig={"file": "rig.yaml", "sha256": "ab"}), tmp_path / "m.json")
    doc = json.loads(p.read_text())
    assert doc["schema"] == SCHEMA and doc["units"] == "mm" and doc["frame"] == "L"
    back = load_taught_point(p)
    assert back.name == "mouth"
    assert np.array_equal(back.xyz_mm, [3.0, 52.5, 141.0])
    assert np.array_equal(back.cov_mm, COV)
    assert doc["sigma_mm"] == pytest.approx([0.2, 0.3, 0.5])
    t = FixedTarget.from_spec(str(p))
    assert t.names == ("mouth",)
    o = t.locate(None, None, None)[0]
    assert np.array_equal(o.cov_mm, COV) and o.extra["origin"] == str(p)
    assert FixedTarget.from_spec(f"{p},name=lips").names == ("lips",)


def _write(tmp_path, doc, name="bad.json"):
    p = tmp_path / name
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return p


GOOD = {
    "schema": SCHEMA,
    "units": "mm",
    "frame": "L",
    "point_mm": [1, 2, 3],
    "cov_mm2": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
}


@pytest.mark.parametrize(
    "change, words",
    [
        ("{not json", "not JSON"),
        ("[1, 2]", "expected a JSON object"),
        ({"schema": "stereodist.rig/1"}, "expected 'stereodist.taught_point/1'"),
        ({"schema": "stereodist.taught_point/9"}, "version .* not supported"),
        ({"units": "m"}, "units is 'm'"),
        ({"frame": "R"}, "frame is 'R'"),
        ({"point_mm": None}, "'point_mm' must"),
        ({"point_mm": [1, 2]}, "'point_mm' must have shape 3, got \\[2\\]"),
        ({"point_mm": [1, 2, "x"]}, "'point_mm' must be numbers"),
        ({"cov_mm2": [1, 2, 3]}, "'cov_mm2' must have shape 3x3"),
        ({"cov_mm2": [[1, 2, 0], [0, 1, 0], [0, 0, 1]]}, "not symmetric"),
        ({"cov_mm2": [[-1, 0, 0], [0, 1, 0], [0, 0, 1]]}, "not positive semi-definite"),
        ({"name": "a,b"}, "'name'"),
    ],
)
def test_each_file_defect_has_its_own_error(tmp_path, change, words):
    doc = change if isinstance(change, str) else {**GOOD, **change}
    p = _write(tmp_path, doc)
    with pytest.raises(TaughtPointFileError, match=words) as e:
        load_taught_point(p)
    assert str(p) in str(e.value)


def test_missing_file_and_missing_keys(tmp_path):
    with pytest.raises(TaughtPointFileError, match=r"no such file.*teach mouth"):
        FixedTarget.from_spec(str(tmp_path / "nope.json"))
    doc = dict(GOOD)
    del doc["cov_mm2"]
    with pytest.raises(TaughtPointFileError, match="missing 'cov_mm2'"):
        load_taught_point(_write(tmp_path, doc))


def test_a_file_taught_with_another_calibration_is_refused(tmp_path):
    rig_a = tmp_path / "a.yaml"
    rig_b = tmp_path / "b.yaml"
    rig_a.write_text("rig a\n")
    rig_b.write_text("rig b\n")
    p = write_taught_point(
        _point(rig={"file": str(rig_a), "sha256": file_sha256(rig_a)}), tmp_path / "m.json"
    )
    assert FixedTarget.from_spec(str(p), calib=str(rig_a)).names == ("mouth",)
    with pytest.raises(InputError, match="another calibration"):
        FixedTarget.from_spec(str(p), calib=str(rig_b))


def test_cross_check_flags_only_a_trusted_disagreeing_face():
    taught = np.array([0.0, 50.0, 150.0])
    cov_t = np.eye(3) * 0.1**2
    face = Observation(
        "face-mouth", xyz_mm=taught + np.array([0, 0, 10.0]), cov_mm=np.eye(3) * 2.0**2
    )
    # 10 mm against sqrt(0.01 + 4) = 2.0 mm: 5 σ > CHECK_K = 3
    v = cross_check(taught, cov_t, face)
    assert v.flag is not None and v.flag.startswith("mouth:")
    assert v.summary["distance_mm"] == pytest.approx(10.0)
    near = Observation(
        "face-mouth", xyz_mm=taught + np.array([0, 0, 4.0]), cov_mm=np.eye(3) * 2.0**2
    )
    assert cross_check(taught, cov_t, near).flag is None  # 2 σ: agree
    hidden = Observation(
        "face-mouth", xyz_mm=taught + np.array([0, 0, 10.0]), cov_mm=np.eye(3) * 4.0
    )
    hidden.flag(DEGRADED, "mouth:face-mouth: lips occluded")
    v = cross_check(taught, cov_t, hidden)
    assert v.flag is None and v.summary["state"] == "unavailable"
    assert cross_check(taught, cov_t, Observation("face-mouth")).summary["state"] == "unavailable"


def test_cross_check_sees_a_slip_across_a_thin_covariance():
    """A face ± thin along one axis (stereo depth across the face) and long along the
    others: a 3 mm difference along the thin axis is 1.4 σ along the difference when
    it also has a 6 mm part along a long axis, but far outside the ellipsoid."""
    from stereodist.targets.fixed import CHECK_K, CHECK_K_3D

    taught = np.array([0.0, 50.0, 150.0])
    cov_t = np.eye(3) * 0.1**2
    cov_f = np.diag([0.5, 5.0, 5.0]) ** 2  # thin along x
    off = np.array([3.0, 6.0, 0.0])
    face = Observation("face-mouth", xyz_mm=taught + off, cov_mm=cov_f)
    v = cross_check(taught, cov_t, face)
    C = cov_t + cov_f
    u = off / np.linalg.norm(off)
    assert np.linalg.norm(off) / np.sqrt(u @ C @ u) < CHECK_K  # the 1D test alone: agree
    m = np.sqrt(off @ np.linalg.solve(C, off))
    assert v.summary["mahalanobis"] == pytest.approx(m, abs=0.01) and m > CHECK_K_3D
    assert v.flag is not None and "Mahalanobis" in v.flag
    # the same size along the long axes only: inside the ellipsoid, agree
    ok = Observation("face-mouth", xyz_mm=taught + np.array([0.0, 6.0, 6.0]), cov_mm=cov_f)
    assert cross_check(taught, cov_t, ok).flag is None


def test_the_ellipsoid_threshold_has_the_one_dimensional_tail():
    """CHECK_K_3D: the χ² (3 dof) quantile whose tail equals CHECK_K σ's two-sided one."""
    from scipy.stats import chi2, norm

    from stereodist.targets.fixed import CHECK_K, CHECK_K_3D

    p = 2 * norm.sf(CHECK_K)
    assert CHECK_K_3D == pytest.approx(np.sqrt(chi2.isf(p, 3)), abs=0.005)


def test_line_of_sight_offset_is_along_the_taught_points_own_ray():
    """The taught point against the lips' tangent plane along its own line of sight:
    the offset is exact for a plane, its σ the plane's depth σ and, along the normal,
    the taught point's σ and the tilt term, with the card's relief in front of the lips
    only, divided by the cosine of the ray against it (a grazing ray sees a normal
    offset long)."""
    from stereodist.targets.fixed import (
        CHECK_MAX_GRAZING_DEG,
        CHECK_NORMAL_SIGMA_RAD,
        CHECK_RELIEF_MM,
        line_of_sight_offset,
    )

    lips = np.array([0.0, 0.0, 150.0])
    n = np.array([0.0, -np.sin(np.radians(60.0)), -np.cos(np.radians(60.0))])  # 60° tilt
    # a point 10 mm behind the lips on the mouth's own ray: +10, lever 0, no relief (a
    # taught disc is in front of the lips, never behind them)
    r, s = line_of_sight_offset(lips * (160 / 150), np.zeros((3, 3)), lips, n, 2.0)
    assert r == pytest.approx(10.0)
    assert s == pytest.approx(2.0)
    # ... 10 mm in front: the card's relief along the normal, 2x along this 60° ray
    r, s = line_of_sight_offset(lips * (140 / 150), np.zeros((3, 3)), lips, n, 2.0)
    assert r == pytest.approx(-10.0)
    assert s == pytest.approx(np.hypot(2.0, CHECK_RELIEF_MM / np.cos(np.radians(60.0))))
    # another ray: exact against the plane (the hit point S solves n·(S - lips) = 0)
    T = np.array([5.0, -8.0, 140.0])
    r, s = line_of_sight_offset(T, np.eye(3) * 0.09, lips, n, 2.0)
    u = T / np.linalg.norm(T)
    hit = (n @ lips) / (n @ u) * u
    assert n @ (hit - lips) == pytest.approx(0.0, abs=1e-9)
    assert r == pytest.approx(np.linalg.norm(T) - np.linalg.norm(hit))
    lever = np.linalg.norm(hit - lips)
    cos_n = abs(n @ u)
    relief = CHECK_RELIEF_MM if r < 0 else 0.0
    want = np.sqrt(4.0 + (0.09 + relief**2 + (CHECK_NORMAL_SIGMA_RAD * lever) ** 2) / cos_n**2)
    assert s == pytest.approx(want)
    # a ray grazing the plane says nothing
    side = np.array([0.0, -np.sin(np.radians(89.0)), -np.cos(np.radians(89.0))])
    assert CHECK_MAX_GRAZING_DEG < 89.0
    assert line_of_sight_offset(lips, np.zeros((3, 3)), lips, side, 2.0) is None


def test_the_taught_points_own_sigma_counts_along_the_normal():
    """The taught point's error moves its offset from the lips' plane by its component
    along the normal over the cosine (across the ray it moves the ray, whose hit on
    the plane slides): at a 55° view an isotropic 0.3 mm is 0.52 mm of offset, not the
    0.3 mm along the ray (Monte Carlo, 20000 draws, within 3 %)."""
    from stereodist.targets.fixed import line_of_sight_offset

    lips = np.array([30.0, -50.0, 158.0])
    v = lips / np.linalg.norm(lips)
    w = np.cross(v, [1.0, 0.0, 0.0])
    n = -v * np.cos(np.radians(55.0)) + w / np.linalg.norm(w) * np.sin(np.radians(55.0))
    T = lips + 6.0 * v  # behind the lips on the mouth's own ray: no card, no lever
    cov = np.eye(3) * 0.3**2
    r, s = line_of_sight_offset(T, cov, lips, n, 0.0)
    assert r == pytest.approx(6.0) and s == pytest.approx(0.3 / np.cos(np.radians(55.0)))
    draws = np.random.default_rng(5).normal(0.0, 0.3, (20000, 3)) + T
    got = [line_of_sight_offset(p, cov, lips, n, 0.0)[0] for p in draws]
    assert np.std(got) == pytest.approx(s, rel=0.03)


def _steep_face(offset):
    """A face seen at 60° (the drinking scene's view): the landmark mouth's ± long
    along the receding face (5 mm), 2 mm across, the lips' depth ±2 mm along the line
    of sight; its tangent plane in ``extra``."""
    lips = np.array([30.0, -50.0, 158.0])
    v = lips / np.linalg.norm(lips)
    n = -v * np.cos(np.radians(60.0)) + np.cross(v, [1.0, 0.0, 0.0]) * np.sin(np.radians(60.0))
    n /= np.linalg.norm(n)
    t1 = v - (v @ n) * n
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    cov = 5.0**2 * np.outer(t1, t1) + 2.0**2 * np.outer(t2, t2) + 2.0**2 * np.outer(v, v)
    face = Observation(
        "face-mouth",
        xyz_mm=lips.copy(),
        cov_mm=cov,
        extra={"lip_normal": n, "lip_depth_sigma_mm": 2.0},
    )
    return lips + offset(v, n, t1), face


def test_cross_check_catches_a_slip_along_the_line_of_sight_at_a_steep_view():
    """10 mm along the line of sight at a 60° view: inside the landmark mouth's ±
    ellipsoid (long along the receding face), but 10 mm behind the lips along the
    taught point's own ray, where only the lips' stereo depth (±2 mm) and a card's
    thickness along the normal count. A taught point 1 mm in front of the lips (the
    teaching disc's card) and one slid 5 mm along the face agree."""
    from stereodist.targets.fixed import CHECK_K_3D

    cov_t = np.eye(3) * 0.3**2
    for sign in (1.0, -1.0):
        taught, face = _steep_face(lambda v, n, t1, s=sign: s * 10.0 * v)
        v = cross_check(taught, cov_t, face)
        assert v.summary["mahalanobis"] < CHECK_K_3D  # the ellipsoid alone: agree
        assert v.summary["state"] == "disagree", v.summary
        assert "along its line of sight" in v.flag
        assert ("behind" in v.flag) == (sign > 0)
    for ok in (lambda v, n, t1: 1.0 * n, lambda v, n, t1: 5.0 * t1):
        taught, face = _steep_face(ok)
        v = cross_check(taught, cov_t, face)
        assert v.summary["state"] == "agree", v.summary
