"""Readers and writers of rig files. The :class:`stereodist.rig.StereoRig` model owns them.

- ``opencv``: OpenCV FileStorage YAML/XML with the node names of OpenCV's stereo
  sample and the seed (M1, D1, M2, D2, R, T, E, F, R1, R2, P1, P2, Q).
"""
