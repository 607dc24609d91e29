"""The cup rim target's parameters (:mod:`.target`, :mod:`.full_search`): what each
bound is and why, one place."""

from __future__ import annotations

import numpy as np

from stereodist.targets.cup_rim.model import SPEC_SIGMA_MM

NAME = "cup-rim"
MIN_VISIBLE = 0.30  # below: INVALID
GOOD_VISIBLE = 0.60  # below: DEGRADED unless the fit is tight
MAX_GAP_DEG = 150.0  # largest unseen arc of a VALID reading (unless tight)
PARTIAL_OK_SIGMA_MM = 0.15  # a partial rim whose centre σ is below this stays VALID ...
PARTIAL_NEAR_SIGMA_MM = 0.20  # ... and up to this, VALID too, the track treating the pair as
# flagged (its next pair's lip analysed, as before): measured on the 74 matrix rows, such
# pairs read within 0.28 mm and 2.2σ up to 0.20 mm (96 pairs), within 0.35 mm but up to
# 3.1σ at 0.20-0.25 (20); the wrong partial arcs (white-dark's far arc against the face,
# 0.55-1.16 mm off) at 0.33-0.51 (docs/rim-matrix.md, "rimlips")
MAX_RESIDUAL_PX = 0.5  # rms residual (px) of a usable fit (clean 0.03-0.06, MJPG 0.06-0.4)
EDGE_BIAS_PX = 0.15  # systematic edge error the covariance allows (circle_to_frame_l_k);
# 0.08 before the matrix: a glaze's rounded rim showed 0.25-0.5 px of radius bias at 4-5 σ
RADIUS_PRIOR_SIGMA_MM = SPEC_SIGMA_MM  # how well a user knows a cup's rim radius
LEARNT_PRIOR_FLOOR_MM = 0.1  # a learnt or taught radius enters the fit no tighter
TRACK_BAND_PX = 8.0  # largest half-width of the first profiles when tracking
TRACK_BAND_MIN_PX = 4.0  # smallest (3 px + twice the last prediction error, in between)
REFINE_BAND_PX = 2.5  # half-width of the profiles around a fitted circle
ED_BAND_PX = 5.0  # half-width around an EdgeDrawing ellipse (not the distorted rim)
FULL_MIN_VISIBLE = 0.5  # a full search's circle must be seen this much in both views
MAX_PAIRS_TRIED = 4  # candidate ellipse pairs fitted by a full search
MAX_PAIRS_SENSITIVE = 6  # ... and by its sensitive pass
REFINE_SHIFT_PX = 1.0  # a tracked fit this close to its prediction is not refined
SEED_ELLIPSES = 2  # per view, the largest ellipses seeded alone when no pair gave the lip
SEED_POINTS = 48  # points of each scale's circle scored in the other view
SEED_RADII_MM = np.arange(22.0, 56.0, 0.25)  # the scales tried (a cup's rim radius)
RING_EVERY = 16  # a sound track with a known cup: the lip's structure every this many pairs
RING_AVERAGE_PAIRS = 6  # a tracked pair showing one edge: the ring over this many pairs ...
RING_AVERAGE_RADIUS_MM = 0.5  # ... tracked at this radius (the same edge)
RESEARCH_EVERY = 3  # a tracked circle not identified as the lip: a whole-image search this often
OUTER_SEARCH = 0.2  # look this far (share of the radius) outside a found circle first
SETTLE_MM = 0.5  # the ring's outer edge this far from the fit: the fit is moved there
MODEL_ID_SHARE = 0.4  # one edge is the model's outer one when within this share of its wall
WEAK_CONTRAST_DN = 4.0  # a weak outer edge the ring found: steps of this many DN ...
WEAK_K_NOISE = 2.0  # ... or this many times the ring's step noise
HALF_MIN_POINTS = 12  # a half of the rim with fewer edges: no check between halves
HALVES_MAX = 6.0  # the halves' disagreement (χ² per parameter) of a VALID reading ...
HALVES_GROSS = 9.0  # above this once, the cup's lip is suspect (a rolled or clear lip) ...
HALVES_SUSPECT = 4.0  # ... its bound then ...
SUSPECT_AGREE_PAIRS = 3  # ... and VALID only after this many pairs in a row within it
HALVES_FULL = 4.0  # ... of a whole-image search's circle (no track behind it)
FAR_HALF_RADIUS_MM = 0.3  # a troubled track re-seated on its far half: that circle's radius
# (the edges' own) this close to the cup's (track.Tracking._far_half)
WHOLE_FROM_FAR_VISIBLE = 0.45  # the far half seen on < MIN_VISIBLE: the whole rim sought
# around its circle is kept when seen on this much (track.Tracking._whole_from_far; near
# the lips white-dark's at 31-34 % were 0.27-0.49 mm short, white-stripes' and
# photo-print's at 46-64 % within 0.17 mm)
#: a whole-image search's circle is never VALID on its own pair: one pair with no track
#: behind it found a wrong circle that passed every check (a bull-nosed white rim whose
#: front shows no step, a photo printed 6 mm below it: 1.7 mm off, the halves at 4.0)
FIRST_SIGHT = "rim: first sight (a whole-image search), not yet confirmed by a tracked pair"
OUTER_FROM_INNER_SIGMA_MM = 0.15  # the width's σ when the outer edge is placed from the inner
GUIDE_MM = 0.25  # the ring's outer edge this far from the fit on a line ...
GUIDE_SHARE = 0.15  # ... on this share of the lines: the fit is guided to it
GUIDE_BAND_PX = 2.0  # half-width of the profiles laid on the ring's outer edge
INSIDE_FLAT_MIN_PX = 4.5  # the rim top's image this wide: checked flat inside the outer edge
FLAT_FALLBACK_SHARE = 0.5  # fewer edges than this share with the inside check: none
FLAT_KNOWN = -1  # the side checked flat there (-1 inside, 0 none)
