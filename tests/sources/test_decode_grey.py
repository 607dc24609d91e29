"""Grey decoding (``decode="grey"``): luma of the MJPG packets, the same frames and clock."""

from __future__ import annotations

import cv2
import numpy as np

from stereodist.sources.capture import decode_grey
from stereodist.sources.video import VideoPairSource
from tests.sources.conftest import mjpg_packets


def test_grey_is_the_luma_of_each_packet_and_close_to_the_bgr_decode(video_pair, decode):
    left, right, fl, _ = video_pair
    ref_l = decode(left)
    packets = mjpg_packets(left)
    with VideoPairSource(left, right, decode="grey") as src:
        pairs = list(src)
        props = src.properties
    assert props["decode"] == "grey" and props["raw_packets"] == [True, True]
    assert len(pairs) == len(ref_l) == len(packets) == 12
    for i, p in enumerate(pairs):
        assert p.left.shape == (480, 640) and p.right.shape == (480, 640)
        # the same JPEG bytes through libjpeg's grey output: bit-identical
        np.testing.assert_array_equal(p.left, cv2.imdecode(packets[i], cv2.IMREAD_GRAYSCALE))
        # the same picture as the BGR decode: apart from strong colour edges (chroma
        # upsampling and clipping of the BGR values; 0.1 % of these pixels, up to 20
        # levels) within 2 grey levels (simulator renders: everywhere, mean 0.76)
        g = cv2.cvtColor(ref_l[i], cv2.COLOR_BGR2GRAY).astype(int)
        assert (np.abs(g - p.left) > 2).mean() < 0.005
        # and closer to the frame that was written than the BGR decode's grey is
        # (measured: mean 0.3 vs 0.9 levels)
        orig = cv2.cvtColor(fl[i], cv2.COLOR_BGR2GRAY).astype(int)
        assert np.abs(orig - p.left).mean() < np.abs(orig - g).mean()
    # the file clock is unchanged in raw-packet mode: frame i at i/30 s
    np.testing.assert_allclose([p.t_left_s for p in pairs], np.arange(12) / 30.0, atol=1e-9)


def test_not_a_jpeg_gives_none():
    assert decode_grey(np.zeros(100, np.uint8)) is None


def test_grey_only_targets_get_grey_images_and_the_same_distances(tmp_path):
    """The runner decodes grey for markers-only targets with a JSON publisher; the
    distances agree with the BGR run (both are rendered truth's estimates)."""
    import io

    from stereodist.bench.live import render_frames
    from stereodist.live.runner import run_live
    from stereodist.outputs.jsonl import JsonLinesPublisher

    rig, frames = render_frames("markers", n=6)
    for k, name in enumerate(("left.avi", "right.avi")):
        vw = cv2.VideoWriter(
            str(tmp_path / name), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480)
        )
        vw.set(cv2.VIDEOWRITER_PROP_QUALITY, 95.0)
        for f in frames:
            vw.write(f[k])
        vw.release()
    dist, modes, states = {}, {}, {}
    for decode in ("bgr", "auto"):
        msgs: list = []
        src = VideoPairSource(tmp_path / "left.avi", tmp_path / "right.avi")
        run_live(
            src,
            rig,
            "marker:3,marker:7",
            publishers=[JsonLinesPublisher(io.StringIO())],
            decode=decode,
            on_message=msgs.append,
        )
        modes[decode] = src.decode
        src.close()
        states[decode] = [m["state"] for m in msgs]
        dist[decode] = np.array([m["distance_raw_mm"] for m in msgs])
    assert modes == {"bgr": "bgr", "auto": "grey"}
    assert states["auto"] == states["bgr"] and "INVALID" not in states["bgr"]
    # ≤ 2 grey levels of rounding move sub-pixel corners by ~0.01 px: a few µm in the
    # distance (measured 4.5 µm max over 44 pairs), 10x below the σ of ~0.03-0.05 mm
    np.testing.assert_allclose(dist["auto"], dist["bgr"], atol=0.01)


def test_colour_targets_or_image_publishers_keep_bgr(video_pair):
    from stereodist.live.runner import run_live
    from stereodist.outputs.base import PublisherBase
    from stereodist.sim import seed_rig

    class Images(PublisherBase):  # a publisher that looks at the images (default)
        def __init__(self) -> None:
            self.shapes: list = []

        def publish(self, msg, *, pair=None) -> None:
            if pair is not None:
                self.shapes.append(pair.left.shape)

        def close(self) -> None:
            pass

    left, right, *_ = video_pair
    pub = Images()
    src = VideoPairSource(left, right)
    run_live(src, seed_rig(), "marker:3,marker:7", publishers=[pub], max_pairs=3)
    src.close()
    assert src.decode == "bgr" and pub.shapes and all(s == (480, 640, 3) for s in pub.shapes)
