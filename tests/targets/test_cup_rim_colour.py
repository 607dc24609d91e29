"""Colour evidence for the rim (targets/cup_rim/colour.py, ycbcr.GreyFrame): cups whose
rim has no luma contrast, measured on a colour channel chosen from the evidence.

Scenes: the cup-rim matrix's ``red`` look (a red glazed mug, rim BGR 50/45/180: luma
86 DN against the plain wall's 90, Cr - Cb +87) and ``grey`` look (rim BGR 94/97/99 on
the 90 DN wall: its chroma 1-2 DN from the wall's), the drinking approach's first 8
pairs at 15 fps (81.5 -> ~78 mm from the lips), MJPG q95 through the ``video:`` source
(grey frames that keep their packets), rendered once per module (~10 s CPU each).
"""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from stereodist.bench.rim_matrix import _pipeline, _read_pairs, render_look
from stereodist.rigio.opencv import read_rig
from stereodist.sources.jpeg import decode_grey, decode_grey_frame, planes_available
from stereodist.targets.cup_rim.colour import colour_channel, has_colour, plain_grey
from stereodist.ycbcr import ColourDemand, GreyFrame, chroma_full

PAIRS = 8


def _jpeg(bgr: np.ndarray) -> np.ndarray:
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok
    return buf.reshape(-1)


def _disc_image() -> np.ndarray:
    """(96, 128, 3) BGR: the red mug's rim colour as a disc on the wall's grey."""
    img = np.full((96, 128, 3), 90, np.uint8)
    cv2.circle(img, (64, 48), 30, (50, 45, 180), -1, cv2.LINE_AA)
    return img


def test_grey_frame_keeps_the_luma_pixels_and_decodes_its_chroma_on_demand():
    """The grey frame's luma is decode_grey's, pixel for pixel, with and without the
    colour demand (one decode of the planes: the same luma, so a cup measured on the
    luma reads the same numbers); its chroma, asked for, is the JPEG's: within 3 DN of
    OpenCV's BGR decode converted to YCrCb away from the disc's edge (4:2:0 chroma,
    interpolated differently at edges), and the colour channel there is the formula's."""
    buf = _jpeg(_disc_image())
    y = decode_grey(buf)
    g = decode_grey_frame(buf)
    assert isinstance(g, GreyFrame) and g.chroma is None
    assert np.array_equal(np.asarray(g), y)
    demand = ColourDemand()
    demand.colour = True
    g2 = decode_grey_frame(buf, demand)
    assert np.array_equal(np.asarray(g2), y)
    if planes_available():
        assert g2.chroma is not None  # one decode gave luma and chroma
    yy, cb, cr = chroma_full(g)
    ref = cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2YCrCb)
    rr = np.hypot(*np.meshgrid(np.arange(128) - 64, np.arange(96) - 48))
    away = np.abs(rr - 30) > 4
    assert np.abs(cr - ref[:, :, 1])[away].max() <= 3
    assert np.abs(cb - ref[:, :, 2])[away].max() <= 3
    c = colour_channel(g, -1).astype(float)
    want = np.clip(yy - 0.5 * (cr - cb), 0, 255)
    assert np.abs(c - want).max() <= 1.0
    # red disc against the grey: a step of ~40 DN in the channel, ~4 DN in luma
    assert abs(c[48, 64] - c[5, 5]) > 30 and abs(float(y[48, 64]) - float(y[5, 5])) < 8
    # a plain grey array has no colour; a slice of a grey frame is a plain array
    assert not has_colour(y) and colour_channel(y, 1) is None
    assert type(plain_grey(g)) is np.ndarray and g[:10].packet is None


def _look(tmp_path_factory, name):
    root = render_look(name, tmp_path_factory.mktemp(f"rim_{name}"), pairs=PAIRS)
    rig = read_rig(root / "rig_truth.yaml")
    truth = json.loads((root / "truth.json").read_text())
    return root, rig, _read_pairs(root, "grey"), truth


@pytest.fixture(scope="module")
def red(tmp_path_factory):
    return _look(tmp_path_factory, "red")


@pytest.fixture(scope="module")
def grey(tmp_path_factory):
    return _look(tmp_path_factory, "grey")


def _run(look, *, luma_only=False, spec="cup-rim"):
    """Each pair through the pipeline (``cup-rim[:R],fixed:<true mouth>``):
    [(state, error mm or None, σ, the rim's extra, reasons)]; ``luma_only``: the frames
    as plain grey arrays (no packet: no colour to choose)."""
    _root, rig, pairs, truth = look
    x, y, z = truth["mouth_rest_mm"]
    pipe = _pipeline(rig, f"{spec},fixed:{x:.4f},{y:.4f},{z:.4f}")
    out = []
    for k, p in enumerate(pairs):
        if luma_only:
            p = dataclasses.replace(p, left=np.array(p.left), right=np.array(p.right))
        m = pipe.process(p)
        d = truth["frames"][k]["distance_mm"]
        err = None if m["distance_mm"] is None else m["distance_mm"] - d
        rim = next(t for t in m["targets"] if t.get("kind") == "cup-rim")
        out.append((m["state"], err, m["sigma_mm"], rim.get("extra") or {}, m["reasons"]))
    return out


def test_the_red_mug_is_measured_on_colour_within_the_bound(red):
    """On luma alone the red mug's rim is mostly the lip's inner edge (`the lip is
    ambiguous`, `one edge of the lip seen`): the luma is VALID on at most 2 of these 8
    pairs (pair 3, the whole-image search's lip placed from its inner edge, branch
    rimcold; pair 6, the search's lip of pair 5 placed from its inner edge and tracked
    by it, branch rimtrack: 0.18 mm, 1.1σ), every VALID reading within the issue's
    bound (0.5 mm and 4σ). With the frames'
    colour the whole-image search finds the lip on the colour channel
    ``Y - 0.5 (Cr - Cb)``, held for the cup: VALID on the last 3 of the 8 pairs
    (measured on merged main: pairs 5-7, 0.12-0.20 mm at 0.5-0.8σ; the earlier pairs
    are first sight, halves disagreeing or ambiguous: DEGRADED), every VALID reading
    within the bound, the lip identified by its ring, the channel reported. (Branch
    rimcolour alone had 7 of 8; the merged search's first circles differ: the
    matrix's red row 42 -> 30 of 61, docs/rim-matrix.md.)"""
    luma = _run(red, luma_only=True)
    assert sum(s == "VALID" for s, *_ in luma) <= 2, [s for s, *_ in luma]
    for s, err, sig, _ex, _r in luma:
        if s == "VALID":
            assert abs(err) <= 0.5 and abs(err) <= 4 * sig, (err, sig)
    assert any("ambiguous" in r or "one edge" in r for *_, rs in luma for r in rs)
    col = _run(red)
    valid = [c for c in col if c[0] == "VALID"]
    assert len(valid) >= 3 and all(c[0] == "VALID" for c in col[-3:]), [c[0] for c in col]
    for _s, err, sig, ex, _r in valid:
        assert abs(err) <= 0.5 and abs(err) <= 4 * sig, (err, sig)
        assert ex["channel"].startswith("colour") and ex["lip"] in ("ring", "model")
        assert abs(ex["radius_mm"] - 40.0) <= 0.3
    assert "first sight" in " ".join(col[0][4])


def test_the_grey_cup_colour_gives_no_lip_and_is_never_valid_and_wrong(grey):
    """The grey cup's chroma is 1-2 DN from the wall's: no colour channel shows its
    lip's outer edge better than the luma (the ring sees it on 21-27 % of the lines in
    every channel, measured), so colour settles nothing. The readings are DEGRADED or
    INVALID with a `rim:` (or `lost:`) reason and no VALID reading is off by more than
    0.5 mm or 4σ (the ambiguous edge is never a guess)."""
    rows = _run(grey)
    for st, err, sig, _ex, reasons in rows:
        if st == "VALID":
            assert abs(err) <= 0.5 and abs(err) <= 4 * sig, (err, sig)
        else:
            assert any(r.startswith(("rim:", "lost:", "recovering", "settling")) for r in reasons)
    assert sum(st == "VALID" for st, *_ in rows) <= 2


@pytest.mark.skipif(not planes_available(), reason="no planes decoder (PyTurboJPEG + libturbojpeg)")
def test_while_the_cup_is_on_colour_its_source_decodes_each_frame_once(red):
    """Read through the real ``video:`` source pair by pair (as ``live`` does): once the
    target measures the red mug on colour it sets the source's colour demand, and from
    the next pair on every frame arrives with its chroma (one planes decode, not the
    luma and then the chroma again); the states are those of frames decoded grey
    first (the same luma, the same chroma)."""
    from stereodist.sources.video import VideoPairSource

    root, rig, _pairs, truth = red
    x, y, z = truth["mouth_rest_mm"]
    pipe = _pipeline(rig, f"cup-rim,fixed:{x:.4f},{y:.4f},{z:.4f}")
    src = VideoPairSource(root / "left.avi", root / "right.avi", decode="grey")
    src.open()
    try:
        states, decoded_with_chroma = [], []
        for _ in range(PAIRS):
            p = src.read()
            decoded_with_chroma.append(p.left.chroma is not None and p.right.chroma is not None)
            states.append(pipe.process(p)["state"])
    finally:
        src.close()
    assert src.colour_demand.colour
    assert not decoded_with_chroma[0] and all(decoded_with_chroma[1:]), decoded_with_chroma
    assert states == [s for s, *_ in _run(red)]


def test_a_cold_start_on_the_red_mug_takes_the_outer_lip_of_the_channels(red):
    """The red mug is bull-nosed and glazed: in ``Y + 0.5 (Cr - Cb)`` (colour+) the ring
    identifies a lip 1.2 mm inside the rim (a shading step on the rounded top, well
    seen: 73-81 % of the rim), in ``Y - 0.5 (Cr - Cb)`` (colour-) the lip at the true
    outer radius (38-45 % seen). A cold start (a new pipeline on pair 0, nothing
    tracked) tries every channel and takes the outer one of two concentric lips (the
    rim is the outermost edge of the cup's top, :func:`.colour.outside_lip`): its
    circle within 1 mm of the truth's centre and 0.3 mm of its radius (was 1.24 mm
    small), on colour-, DEGRADED (first sight), with and without ``:40``."""
    _root, rig, pairs, truth = red
    x, y, z = truth["mouth_rest_mm"]
    rim = truth["frames"][0]["rim"]
    for spec in ("cup-rim", "cup-rim:40"):
        pipe = _pipeline(rig, f"{spec},fixed:{x:.4f},{y:.4f},{z:.4f}")
        m = pipe.process(pairs[0])
        e = next(t for t in m["targets"] if t.get("kind") == "cup-rim")
        prim = e["primitive"]
        assert np.linalg.norm(np.subtract(prim["centre_mm"], rim["centre_mm"])) <= 1.0
        assert abs(prim["radius_mm"] - rim["radius_mm"]) <= 0.3, prim["radius_mm"]
        assert m["state"] == "DEGRADED" and e["extra"]["channel"] == "colour-"
        assert any("first sight" in r for r in m["reasons"])


def test_outside_lip_is_concentric_and_larger_within_a_lip_width():
    """:func:`.colour.outside_lip`: a circle 1.2 mm larger about the same centre and
    axis is outside; the same circle, a smaller one, one 2 mm off-centre, one tilted
    15°, one 7 mm larger (beyond 15 % of 40 mm) are not."""
    from types import SimpleNamespace as NS

    from stereodist.targets.cup_rim.colour import outside_lip

    def cand(c, n, r):
        n = np.asarray(n, float)
        return NS(fit=NS(centre=np.asarray(c, float), normal=n / np.linalg.norm(n), radius=r))

    b = cand((0, 0, 150), (0, 0, 1), 38.8)
    assert outside_lip(cand((0.3, 0, 150), (0, 0, 1), 40.0), b)
    assert not outside_lip(cand((0, 0, 150), (0, 0, 1), 38.8), b)
    assert not outside_lip(b, cand((0, 0, 150), (0, 0, 1), 40.0))
    assert not outside_lip(cand((2.0, 0, 150), (0, 0, 1), 40.0), b)
    assert not outside_lip(cand((0, 0, 150), (0, np.tan(np.radians(15)), 1), 40.0), b)
    assert not outside_lip(cand((0, 0, 150), (0, 0, 1), 45.8), b)
