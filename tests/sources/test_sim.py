"""The simulated live source: delivery faults, clock, truth, looping, cache, pacing."""

from __future__ import annotations

import time

import numpy as np
import pytest

from stereodist.errors import EndOfStreamError, InputError
from stereodist.sources import SIM_DEFAULT_N_FRAMES, SideLostError, open_source
from stereodist.sources.sim import SimSource


def _drain(src):
    out = []
    with src:
        while True:
            try:
                out.append(src.read())
            except SideLostError as exc:
                out.append(exc)
            except EndOfStreamError:
                return out


@pytest.fixture(scope="module")
def faulty_run():
    """4 pairs with every delivery fault (rendered once for the module, perfect images)."""
    spec = (
        "sim:fps=30,n_frames=4,prerender=true,effects=none,"
        "faults=freeze:right:1-2+stop:left:2-3+skew:12.5:3-4"
    )
    return _drain(open_source(spec))


def test_delivery_faults(faulty_run):
    p0, p1, lost, p3 = faulty_run
    # freeze: the right camera repeats its last image (identical pixels and digest)
    assert p1.right is p0.right and p1.right_hash == p0.right_hash
    assert p1.truth["delivered"] == {"left": "rendered", "right": "frozen"}
    # ...while the left one goes on (the scene moves: every left image differs)
    assert len({p.left_hash for p in (p0, p1, p3)}) == 3
    assert p3.truth["delivered"] == {"left": "rendered", "right": "rendered"}
    # stop: a SideLostError naming the side, and the index advances past it
    assert isinstance(lost, SideLostError) and lost.side == "left" and lost.index == 2
    assert [p.index for p in (p0, p1, p3)] == [0, 1, 3]
    # skew on the right timestamp; the simulated clock gives t = i / fps on the left
    assert p3.skew_s == pytest.approx(0.0125) and p0.skew_s == p1.skew_s == 0.0
    for p in (p0, p1, p3):
        assert p.t_left_s == pytest.approx(p.index / 30.0)
        assert p.truth["index"] == p.index and p.truth["t_right_s"] == p.t_right_s


def test_truth_travels_with_every_pair(faulty_run):
    p0 = faulty_run[0]
    d = p0.truth["targets"]
    a = np.asarray(d["red-circle-1"]["xyz_mm"])
    b = np.asarray(d["red-circle-2"]["xyz_mm"])
    assert p0.truth["distance_mm"] == pytest.approx(float(np.linalg.norm(a - b)))
    assert set(d) == {"red-circle-1", "red-circle-2", "marker:7", "mouth"}


def test_loop_cache_and_pacing(tmp_path):
    kw = dict(fps=20.0, n_frames=2, effects="none", cache_dir=tmp_path, workers=1)
    first = SimSource(prerender=True, loop=True, **kw)
    with first:
        pairs = [first.read() for _ in range(5)]
    # looping: indices and time go on, images and truth repeat with period n_frames
    assert [p.index for p in pairs] == [0, 1, 2, 3, 4]
    assert pairs[4].t_left_s == pytest.approx(4 / 20.0)
    np.testing.assert_array_equal(pairs[2].left, pairs[0].left)
    assert pairs[3].truth["targets"] == pairs[1].truth["targets"]
    assert pairs[3].meta["render_index"] == 1
    assert len(list(tmp_path.glob("*_left.png"))) == 2
    # a second source with the same configuration reads the cache: same pixels
    again = SimSource(realtime=True, **kw)
    t0 = time.monotonic()
    with again:
        b = [again.read() for _ in range(2)]
    elapsed = time.monotonic() - t0
    np.testing.assert_array_equal(b[1].right, pairs[1].right)
    # realtime pacing: pair 1 is not delivered before 1/20 s after pair 0
    assert elapsed >= 0.05 - 1e-3
    with again:
        again.read(), again.read()
        with pytest.raises(EndOfStreamError):
            again.read()


def test_options_and_errors():
    src = open_source("sim:speed_mm_s=35,fps=15")
    props = src.properties
    assert props["kind"] == "sim" and props["fps"] == 15.0 and props["speed_mm_s"] == 35.0
    assert props["clock"] == "sim" and props["width"] == 640
    # a spec without n_frames is finite (SIM_DEFAULT_N_FRAMES); the class default is endless
    assert props["n_frames"] == SIM_DEFAULT_N_FRAMES and SimSource().n_frames is None
    with pytest.raises(InputError, match="no option 'colour'"):
        open_source("sim:colour=red")
    with pytest.raises(InputError, match="unknown target 'nose'"):
        open_source("sim:faults=occlude:left:nose:1-3")
    with pytest.raises(InputError, match="need n_frames"):
        SimSource(loop=True)
    with pytest.raises(InputError, match="effects"):
        SimSource(effects="fancy")
