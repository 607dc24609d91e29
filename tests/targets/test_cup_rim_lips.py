"""The rim close to the lips (issue 17; docs/cup-rim.md "Flags" and "How it works" 5):
the matrix's approach (61 pairs at 15 fps, 80 mm to the lips, MJPG q95 through the
``video:`` source), rendered once per module (about a minute per look), the last 17
pairs (pairs 44-60, under 15 mm from the lips: the face behind and against the rim).

* ``random-5`` (a blue cup, tea, plain background): there the rim is seen on 32-58 %
  of the rim per view; main left every such pair whose centre σ was over 0.15 mm
  DEGRADED (`rim: N% of the rim visible ...`, centre σ 0.15-0.23 mm), though its
  distances were within 0.26 mm (0.9σ): 2 of the 17 VALID. A partial rim whose centre
  σ is up to PARTIAL_NEAR_SIGMA_MM (0.20 mm) is VALID now, the track treating that
  pair as flagged (the lip analysed on the next pair).
* ``white-stripes`` (a striped white cup): at pair 52 the track's near half took a
  stripe's edge (its edges not one circle), the far half alone was seen on 25 % of the
  rim (INVALID, two pairs recovering); its circle now seats the whole rim's profiles.
"""

from __future__ import annotations

import pytest

from stereodist.bench.rim_matrix import approach_rows
from tests.targets.rim_rows import rim_extra, valid_right

NEAR = 44  # pairs from here on: under 15 mm from the lips


def _near(rows):
    return rows[NEAR:]


@pytest.fixture(scope="module")
def blue(approaches):
    return approaches.rows("random-5", 61, specs=("cup-rim", "cup-rim:40"))


@pytest.fixture(scope="module")
def stripes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("rim_stripes")
    return approach_rows("white-stripes", folder, specs=("cup-rim",))["cup-rim"]


def test_a_partial_rim_near_the_lips_is_valid_and_right(blue):
    """random-5's last 17 pairs: VALID on at least 8 (main 2; measured 17 since the held
    pairs are polished too, ``flicker``), each within 0.5 mm and 4σ. With ``:40`` some
    stay partial rims VALID by their σ (``partial_arc`` in the rim's extras, 0.15-0.20
    mm): at least 4 (measured 6 on merged main; none before the bound), every one right.
    The whole approach, both specs: every VALID reading right."""
    for spec in ("cup-rim", "cup-rim:40"):
        valid_right(blue[spec])
    near = _near(blue["cup-rim"])
    assert valid_right(near) >= 8, "".join(m["state"][0] for m, _, _ in near)
    near40 = _near(blue["cup-rim:40"])
    partial = [m for m, _, _ in near40 if m["state"] == "VALID" and "partial_arc" in rim_extra(m)]
    assert len(partial) >= 4, "".join(m["state"][0] for m, _, _ in near40)
    assert all(0.15 < rim_extra(m)["partial_arc"] <= 0.20 for m in partial)


def test_a_striped_cups_rim_at_the_lips_is_not_lost(stripes):
    """white-stripes' last 17 pairs: none INVALID (main: pair 52, the far half on 25 %
    of the rim, then two pairs recovering), VALID on at least 16 (measured 17; main 14),
    each within 0.5 mm and 4σ (measured ≤ 0.20 mm, 1.6σ)."""
    near = _near(stripes)
    assert all(m["state"] != "INVALID" for m, _, _ in near)
    assert valid_right(near) >= 16, "".join(m["state"][0] for m, _, _ in near)
