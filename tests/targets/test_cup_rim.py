"""targets/cup_rim.py against the simulator's exact truth.

Scenes: ``bench.drinking.RimSheet`` (a bright rim annulus with the darker inner wall
and liquid inside it on a dark surround: its outer edge is a 3D circle of known
centre, normal and radius; the inner edges must not be taken for the rim) rendered
on the seed rig (k1 ≈ -0.34) with blur, vignetting, uneven light and a gain
difference; sensor noise (2 DN) is drawn per seed on one noise-free render
(``bench.drinking.noisy``: the simulator's noise model), so a Monte Carlo costs one
render. Renders are cached per module (~1.3 s each).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from stereodist.bench.drinking import mouth_near, noisy, rim_scene
from stereodist.errors import InputError
from stereodist.geometry.primitives import Point3D, point_circle_distance, primitive_distance
from stereodist.geometry.sparse_stereo import SparseStereo
from stereodist.sim import Effects, render_pair, seed_rig
from stereodist.targets.base import DEGRADED, INVALID, Target, split_specs
from stereodist.targets.cup_rim import CupRimTarget, edge_profiles
from stereodist.targets.cup_rim.params import FIRST_SIGHT

R_MM = 40.0


@functools.lru_cache(maxsize=1)
def _stereo() -> SparseStereo:
    return SparseStereo(seed_rig())


@functools.cache
def _render(centre, tilt, visible=1.0, radius=R_MM):
    scene, truth = rim_scene(centre, tilt_deg=tilt, radius_mm=radius, visible=visible)
    pair = render_pair(seed_rig(), scene, effects=Effects(noise_sigma_dn=0.0))
    return pair, truth


def _locate(target, pair, seed):
    [obs] = target.locate(
        noisy(pair.left, 2.0, 2 * seed), noisy(pair.right, 2.0, 2 * seed + 1), _stereo()
    )
    return obs


def _errors(obs, truth):
    c, n, r = truth
    ci = obs.circle
    return (
        float(np.linalg.norm(ci.centre - c)),
        float(np.degrees(np.arccos(min(1.0, abs(ci.normal @ n))))),
        abs(ci.radius - r),
    )


BASE = ((0.0, 10.0, 150.0), 20.0)


class TestSpec:
    def test_registered_kind_and_arg(self):
        [s] = split_specs("cup-rim:42.5")
        assert (s.kind, s.arg) == ("cup-rim", "42.5")
        assert CupRimTarget.from_spec("42.5").radius_mm == 42.5
        t = CupRimTarget.from_spec(None)
        assert t.radius_mm is None and t.names == ("cup-rim",) and t.kind == "cup-rim"

    @pytest.mark.parametrize("arg", ["abc", "-3", "0", "1e4", "nan"])
    def test_bad_radius(self, arg):
        with pytest.raises(InputError, match="cup-rim"):
            CupRimTarget.from_spec(arg)


class TestAccuracy:
    @pytest.mark.parametrize(
        ("centre", "tilt"),
        [((0.0, 10.0, 80.0), 0.0), BASE, ((10.0, 20.0, 250.0), 40.0)],
    )
    def test_against_truth(self, centre, tilt):
        """Centre, normal and radius vs truth, from a full search. Bounds: 10x the
        median errors measured over depth 80-250 mm and tilt 0-40° (0.002-0.02 mm,
        0.005-0.08°, docs/cup-rim.md), far below the 0.5 mm the drinking task needs;
        the outer edge, not the inner one 4 mm inside, is the rim (radius within 0.2).
        A whole-image search's circle is DEGRADED on its own pair (first sight) and
        nothing else; the next pair, tracked from it, is unflagged."""
        pair, truth = _render(centre, tilt)
        t = CupRimTarget()
        obs = _locate(t, pair, 0)
        assert obs.kind == "cup-rim" and obs.name == "cup-rim"
        assert obs.flags == [(DEGRADED, FIRST_SIGHT)], obs.flags
        nxt = _locate(t, pair, 1)
        assert nxt.extra["search"] == "track" and not nxt.flags, nxt.flags
        assert _errors(nxt, truth)[0] < 0.2
        ce, ne, re_ = _errors(obs, truth)
        assert ce < 0.2 and ne < 0.8 and re_ < 0.2, (ce, ne, re_)
        assert obs.extra["search"] == "full"
        assert min(obs.extra["visible_left"], obs.extra["visible_right"]) > 0.7

    def test_centre_pixels_are_the_projection_of_the_3d_centre(self):
        pair, truth = _render(*BASE)
        obs = _locate(CupRimTarget(), pair, 0)
        st = _stereo()
        rig = st.rig
        ql = rig.left.project(truth[0][None])[0]
        qr = rig.right.project((rig.R @ truth[0] + rig.T)[None])[0]
        # the centre is good to ~0.01 mm: 0.05 px at 150 mm
        assert np.linalg.norm(obs.left_px - ql) < 0.05
        assert np.linalg.norm(obs.right_px - qr) < 0.05
        np.testing.assert_allclose(st.rectify_left(obs.left_px[None])[0], obs.rect_left, atol=1e-3)
        np.testing.assert_allclose(
            st.rectify_right(obs.right_px[None])[0], obs.rect_right, atol=1e-3
        )
        assert abs(obs.rect_left[1] - obs.rect_right[1]) < 1e-6  # one 3D point: same row

    def test_distance_sigma_covers_the_error(self):
        """Monte Carlo over 24 noise seeds at 150 and 250 mm: the rim-to-mouth distance
        (mouth 10 mm over the rim) is within its stated 2σ on ≥ 90 % of readings."""
        inside, n = 0, 0
        for centre, tilt in (BASE, ((10.0, 20.0, 250.0), 40.0)):
            pair, truth = _render(centre, tilt)
            mouth = mouth_near(truth)
            d_true, _ = point_circle_distance(mouth, *truth)
            for k in range(12):
                obs = _locate(CupRimTarget(), pair, 100 + k)
                d, s = primitive_distance(Point3D(mouth, np.zeros((3, 3))), obs.circle)
                inside += abs(d - d_true) <= 2 * s
                n += 1
        assert inside / n >= 0.9, inside / n

    def test_radius_prior(self):
        """With R known the radius σ shrinks towards the prior's and the fit stays
        on the truth."""
        pair, truth = _render(*BASE)
        free = _locate(CupRimTarget(), pair, 3)
        prior = _locate(CupRimTarget(R_MM, radius_sigma_mm=0.005), pair, 3)
        assert prior.circle.cov[6, 6] < free.circle.cov[6, 6]
        assert _errors(prior, truth)[0] < 0.2


class TestTracking:
    def test_tracking_agrees_with_full_search(self):
        """The same pair tracked (from the last pose) and searched from scratch: the
        two centres agree within 3σ of the reading (same edges up to the profiles'
        placement)."""
        pair, _truth = _render(*BASE)
        t = CupRimTarget()
        full = _locate(t, pair, 5)
        tracked = _locate(t, pair, 5)
        assert (full.extra["search"], tracked.extra["search"]) == ("full", "track")
        s = np.sqrt(np.trace(full.circle.cov[:3, :3]))
        assert np.linalg.norm(full.circle.centre - tracked.circle.centre) < 3 * s

    def test_tracks_a_moving_rim(self):
        """The rim moves 3 mm and tilts 3° between pairs (90 mm/s at 30 fps): tracking
        follows it; a 10 mm jump loses the track but the full search in the same
        pair finds the rim."""
        a, _ = _render(*BASE)
        b, truth_b = _render((2.0, 8.0, 148.0), 23.0)
        c, truth_c = _render((8.0, 4.0, 143.0), 28.0)
        t = CupRimTarget()
        _locate(t, a, 0)
        obs = _locate(t, b, 1)
        assert obs.extra["search"] == "track" and not obs.flags
        assert _errors(obs, truth_b)[0] < 0.2
        t = CupRimTarget()
        _locate(t, a, 0)
        obs = _locate(t, c, 2)
        assert not obs.flags and _errors(obs, truth_c)[0] < 0.2

    def test_lost_then_found(self):
        """No rim: INVALID with a rim: reason and no circle; the next pair with the rim
        is found by a full search."""
        empty = render_pair(seed_rig(), [], effects=Effects(noise_sigma_dn=0.0))
        t = CupRimTarget()
        pair, truth = _render(*BASE)
        _locate(t, pair, 0)
        obs = _locate(t, empty, 1)
        assert obs.circle is None and obs.flags[0][0] == INVALID
        assert obs.flags[0][1].startswith("rim:")
        obs = _locate(t, pair, 2)
        assert obs.extra["search"] == "full" and _errors(obs, truth)[0] < 0.2


class TestPartialRim:
    @pytest.mark.parametrize("visible", [0.5, 0.33, 0.2])
    def test_hidden_rim_is_not_valid_and_wrong(self, visible):
        """A hand 10 mm in front hides part of the rim while it is tracked (and when
        searched from scratch): over 6 noise seeds no reading is VALID and off by
        more than max(3σ, 0.5 mm) in the rim-to-mouth distance; a third or less of
        the rim is never VALID."""
        clean, _ = _render(*BASE)
        pair, truth = _render(*BASE, visible=visible)
        mouth = Point3D(mouth_near(truth), np.zeros((3, 3)))
        d_true, _ = point_circle_distance(mouth.xyz, *truth)
        for k in range(6):
            for track in (True, False):
                t = CupRimTarget()
                if track:
                    _locate(t, clean, 50 + k)
                obs = _locate(t, pair, k)
                if obs.flags:
                    assert all(r.startswith("rim:") for _, r in obs.flags)
                    continue
                assert visible > 0.4, obs.extra
                d, s = primitive_distance(mouth, obs.circle)
                assert abs(d - d_true) <= max(3 * s, 0.5), (d - d_true, s, obs.extra)
                # and the visible arc is reported as seen
                assert min(obs.extra["visible_left"], obs.extra["visible_right"]) < 0.7

    def test_half_rim_tracked_stays_measurable(self):
        """Half the rim hidden while tracked: still measured (VALID or DEGRADED), the
        centre within 3σ + 0.05 mm of the truth."""
        clean, _ = _render(*BASE)
        pair, truth = _render(*BASE, visible=0.5)
        t = CupRimTarget()
        _locate(t, clean, 7)
        obs = _locate(t, pair, 8)
        assert obs.circle is not None and not any(s == INVALID for s, _ in obs.flags)
        s = np.sqrt(np.trace(obs.circle.cov[:3, :3]))
        assert _errors(obs, truth)[0] < 3 * s + 0.05


def test_edge_profiles_subpixel_on_a_synthetic_step():
    """Vertical step edges at 20 sub-pixel phases (area-sampled, blurred σ 0.7 px,
    8-bit): the area-based edge (in a window re-centred on it) has a mean error
    < 0.005 px and a max < 0.045 px over the phases (measured 0.0001 / 0.032, the rest
    8-bit rounding; a 50 % crossing of the interpolated samples has 0.02 / 0.12),
    whichever polarity; a flat profile or the wrong polarity gives no edge."""
    import cv2

    ss = 16
    xs = (np.arange(48)[:, None] + (np.arange(ss) + 0.5) / ss - 0.5).ravel()
    pts = np.array([[18.0, 20.0]])
    nrm = np.array([[1.0, 0.0]])
    for polarity in (1, -1):
        errs = []
        for x0 in np.arange(20.0, 21.0, 0.05):
            cov = (xs > x0).reshape(48, ss).mean(axis=1)
            img = np.repeat((60 + 150 * cov)[None, :], 40, axis=0)
            img = cv2.GaussianBlur(img, (0, 0), 0.7)
            if polarity < 0:
                img = 270 - img
            u8 = np.clip(np.rint(img), 0, 255).astype(np.uint8)
            e, ok, sign = edge_profiles(u8, pts, nrm, half_px=5.0)
            assert ok.all() and sign[0] == polarity
            errs.append(e[0, 0] - x0)
            _, ok, _ = edge_profiles(u8, pts, nrm, half_px=5.0, polarity=np.array([-polarity]))
            assert not ok.any()
        assert abs(np.mean(errs)) < 0.005 and np.max(np.abs(errs)) < 0.045, errs
    flat = np.full((40, 48), 100, np.uint8)
    _, ok, _ = edge_profiles(flat, pts, nrm, half_px=5.0)
    assert not ok.any()


# ----------------------------------------------------------------------------- real cup
# The simulator's ray-cast cup (sim/cup.py: outer and inner wall, a 3.5 mm rim annulus,
# coffee, a handle) and the drinking sequence (sim/drinking.py: helmet cameras, the
# textured face behind the cup near contact, faults). Renders take 1-4 s each.


def _cup_pair(base_centre, axis, jpeg=80):
    from stereodist.sim.cup import Cup, cup_pose, rim_truth

    scene = [(Cup(), cup_pose(base_centre, axis))]
    pair = render_pair(seed_rig(), scene, effects=Effects(jpeg_quality=jpeg))
    rim = rim_truth(seed_rig(), scene)
    return pair, (rim.centre_L, rim.normal_L, rim.radius_mm)


@functools.cache
def _drinking(n, fps, faults, indices):
    from stereodist.sim.drinking import drinking_jobs, render_drinking_frame

    jobs = drinking_jobs(n, fps=fps, effects=Effects(jpeg_quality=90), faults=faults)
    return [render_drinking_frame(jobs[i]) for i in indices]


def _truth_circle(tr):
    rim = tr["rim"]
    return np.array(rim["centre_mm"]), np.array(rim["normal"]), float(rim["radius_mm"])


class _Fixed(Target):
    """An image-free point (a taught mouth), for the pipeline test: not under test."""

    kind = "fixed"

    def __init__(self, xyz):
        self.names = ("mouth",)
        self.xyz = np.asarray(xyz, np.float64)

    def locate(self, left, right, stereo):
        from stereodist.targets.base import Observation

        return [
            Observation(
                "mouth", kind="fixed", xyz_mm=self.xyz, cov_mm=np.eye(3) * 1e-6, image_free=True
            )
        ]

    def reset(self):
        pass


class TestRealCup:
    @pytest.mark.parametrize(
        ("base", "axis"),
        [
            ((0.0, 80.0, 150.0), (0.0, -1.0, -0.6)),  # seen from above-front
            ((30.0, 60.0, 200.0), (0.0, -1.0, -0.4)),  # nearly from the side: a flat ellipse
            ((0.0, 60.0, 250.0), (0.0, -1.0, -0.8)),  # EdgeDrawing finds the inner edge + base
        ],
    )
    def test_ray_cast_cup(self, base, axis):
        """The outer top edge of a rendered cup (not its inner edge, the liquid's or
        the base's circle): centre within 3σ (+0.05 mm) and 0.5 mm, radius within
        0.2 mm (measured 0.02-0.23 mm, docs/cup-rim.md)."""
        pair, truth = _cup_pair(base, axis)
        [obs] = CupRimTarget().locate(pair.left, pair.right, _stereo())
        assert obs.flags == [(DEGRADED, FIRST_SIGHT)], obs.flags
        ce, ne, re_ = _errors(obs, truth)
        s = np.sqrt(np.trace(obs.circle.cov[:3, :3]))
        assert ce < min(3 * s + 0.05, 0.5) and re_ < 0.2 and ne < 1.0, (ce, s, ne, re_)

    def test_drinking_pipeline_end_to_end(self):
        """MeasurementPipeline with cup-rim and a fixed mouth on three pairs of the
        drinking sequence (80 mm, 40 mm and ~3 mm from the lips; the face right behind
        the rim at the end), each pair given twice to a new pipeline (the second copy
        with 1 DN of noise: not a repeated frame): the first DEGRADED ``first sight``
        (a whole-image search's circle, not yet confirmed), the second, tracked from
        it, VALID, the rim-to-mouth distance within 0.5 mm and 3σ of the truth on both
        (measured on 56 pairs: ≤ 0.15 mm, ≤ 2.5σ)."""
        from stereodist.live.filter import FilterConfig
        from stereodist.live.pipeline import MeasurementPipeline
        from stereodist.sources.base import FramePair

        frames = _drinking(40, 10.0, None, (0, 20, 38))
        for k, (left, right, tr) in enumerate(frames):
            mouth = np.array(tr["mouth"]["xyz_mm"])
            pipe = MeasurementPipeline(
                seed_rig(), [CupRimTarget(), _Fixed(mouth)], filter=FilterConfig(enabled=False)
            )
            first = pipe.process(
                FramePair(index=0, left=left, right=right, t_left_s=0.0, t_right_s=0.0)
            )
            assert first["state"] == "DEGRADED" and first["reasons"] == [FIRST_SIGHT], first
            m = pipe.process(
                FramePair(
                    index=1,
                    left=noisy(left, 1.0, 2 * k),
                    right=noisy(right, 1.0, 2 * k + 1),
                    t_left_s=1 / 15,
                    t_right_s=1 / 15,
                )
            )
            assert m["state"] == "VALID", m["reasons"]
            for msg in (first, m):
                err = abs(msg["distance_mm"] - tr["distance_mm"])
                assert err < min(0.5, 3 * msg["sigma_mm"]), (err, msg["sigma_mm"], tr)

    def test_hand_over_the_rim_is_not_valid_and_wrong(self):
        """A hand hides ~75 % of the rim in the left view (pairs 8-): tracked into it,
        no reading is VALID and off by more than 0.5 mm; once the hand is fully there
        the rim is INVALID (rim: reason), never the cup's base found behind it."""
        frames = _drinking(14, 10.0, ("hand:left:8-14",), tuple(range(7, 11)))
        t = CupRimTarget()
        states = []
        for left, right, tr in frames:
            [obs] = t.locate(left, right, _stereo())
            if not obs.flags:
                assert _errors(obs, _truth_circle(tr))[0] < 0.5
            else:
                assert all(r.startswith("rim:") for _, r in obs.flags)
            states.append(obs.flags[0][0] if obs.flags else "VALID")
        assert states[-1] == INVALID and states[-2] == INVALID, states

    def test_cup_leaving_a_view_is_invalid_within_two_pairs(self):
        """The cup slides out of the right view (entirely out from pair 25): tracked
        through it, every VALID reading is within 0.5 mm of the truth and the reading
        is INVALID with a rim: reason by pair 26 (within 2 pairs)."""
        idx = tuple(range(22, 27))
        frames = _drinking(40, 10.0, ("leave:right:20-40",), idx)
        t = CupRimTarget()
        states = {}
        for i, (left, right, tr) in zip(idx, frames, strict=True):
            [obs] = t.locate(left, right, _stereo())
            if not obs.flags:
                assert _errors(obs, _truth_circle(tr))[0] < 0.5
            states[i] = obs.flags[0] if obs.flags else ("VALID", "")
        assert states[26][0] == INVALID and states[26][1].startswith("rim:"), states


class TestGrey:
    """The rim finder works on grey: ``image_needs = "grey"`` lets ``live`` decode
    only the JPEG's luma (docs/cup-rim.md, "Speed")."""

    def test_grey_input_gives_the_bgr_result_exactly(self):
        """A BGR pair and the same pair converted to grey (cv2.cvtColor, what
        edge_profiles does per ROI and the full search per image) give the same rim,
        bit for bit, on a full search and on the tracked pair after it: the target
        looks at no colour."""
        import cv2

        pair, _truth = _cup_pair((0.0, 80.0, 150.0), (0.0, -1.0, -0.6))
        grey = [cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) for im in (pair.left, pair.right)]
        a, b = CupRimTarget(), CupRimTarget()
        for search in ("full", "track"):
            [oa] = a.locate(pair.left, pair.right, _stereo())
            [ob] = b.locate(grey[0], grey[1], _stereo())
            assert oa.extra["search"] == ob.extra["search"] == search
            np.testing.assert_array_equal(oa.circle.centre, ob.circle.centre)
            np.testing.assert_array_equal(oa.circle.normal, ob.circle.normal)
            np.testing.assert_array_equal(oa.circle.cov, ob.circle.cov)
            assert oa.flags == ob.flags

    def test_pipeline_with_a_fixed_point_needs_grey_only(self):
        """cup-rim + fixed:X,Y,Z declare grey (the runner then decodes the luma);
        a fixed point cross-checked by a target that needs colour does not."""
        from stereodist.live.pipeline import MeasurementPipeline
        from stereodist.targets.fixed import FixedTarget, TaughtPoint

        assert CupRimTarget.image_needs == "grey"
        pipe = MeasurementPipeline(seed_rig(), "cup-rim,fixed:30,-50,160")
        assert pipe.image_needs == "grey"
        point = FixedTarget.from_spec("30,-50,160").point
        assert isinstance(point, TaughtPoint)

        class _Colour:
            image_needs = "colour"

        assert FixedTarget(point, check=_Colour()).image_needs == "colour"
        assert FixedTarget(point, check=object()).image_needs == "colour"


def test_the_flat_side_of_an_edge():
    """The side checked flat beyond an edge (``edges_rows_k``'s ``flat``): a step from
    a flat level into a shaded one (15 DN/px) is found when the flat side is asked
    (outside for a flat outside, inside for a flat inside), refused when the other side
    is, and found with neither, at the same position whichever check let it through
    (within 0.5 px of the step: the shading beside it biases the area a little)."""
    import cv2

    from stereodist.targets.cup_rim.edges import profile_geometry, sample_view
    from stereodist.targets.cup_rim.edges_kernels import edges_rows_k

    xs = np.arange(60, dtype=np.float64)
    ramp = 15.0 * np.abs(xs - 30.3)  # not flat: a shading or a texture, 15 DN per px
    for inside_flat in (True, False):
        if inside_flat:
            row = np.where(xs < 30.3, 200.0, 40.0 + ramp)  # flat inside, not outside
        else:
            row = np.where(xs < 30.3, 210.0 - ramp, 60.0)  # flat outside, not inside
        img = cv2.GaussianBlur(np.repeat(row[None], 20, axis=0), (0, 0), 0.7)
        u8 = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        q, m = np.array([[30.0, 10.0]]), np.array([[1.0, 0.0]])
        ns, k_lvl, k_flat, te = profile_geometry(4.0)
        te_in = np.concatenate([te[0] - 0.5 * np.arange(k_flat, 0, -1), te])
        found = {}
        for side in (1, -1, 0):
            prof, inside, sel = sample_view(u8, q, m, te_in, 4.0)
            e, ok = np.full((1, 2), np.nan), np.zeros(1, bool)
            sign = np.zeros(1, np.int8)
            edges_rows_k(
                prof, inside, sel, q, m, np.zeros(1, np.int8), ns, k_lvl, k_flat, te, 12.0,
                e, ok, sign, np.array([side], np.int8), k_flat,
            )  # fmt: skip
            found[side] = e[0, 0] if ok[0] else None
        flat_side, textured = (-1, 1) if inside_flat else (1, -1)
        assert found[flat_side] is not None and found[0] is not None, found
        assert found[textured] is None, found
        assert found[flat_side] == pytest.approx(found[0], abs=1e-12)
        assert abs(found[0] - 30.3) < 0.5, found
