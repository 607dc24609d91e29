"""stereodist: close-range metrology with a cheap stereo camera rig.

Conventions (frames, units, pose direction, pixel centres) are in
``docs/conventions.md``; in short: millimetres everywhere, the left camera frame
is the rig frame, ``x_right = R @ x_left + T``, pixels are (x, y) with pixel
centres at integer coordinates.
"""

__version__ = "0.1.0"
