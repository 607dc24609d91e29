"""Kalibr camchain YAML (``camchain.yaml``) for a two-camera rig.

Kalibr (ethz-asl/kalibr) writes one block per camera::

    cam0:
      camera_model: pinhole
      intrinsics: [fu, fv, pu, pv]            # fx, fy, cx, cy (px)
      distortion_model: radtan
      distortion_coeffs: [k1, k2, r1, r2]     # OpenCV's k1, k2, p1, p2
      resolution: [width, height]
      rostopic: /cam0/image_raw
    cam1:
      T_cn_cnm1:                              # 4x4, maps cam0 points into cam1
      - [r11, r12, r13, t1]
      - ...
      cam_overlaps: [0]
      ...

``T_cn_cnm1`` is exactly our ``x_R = R x_L + T`` with its translation in **metres**;
converted to millimetres here and nowhere else.

Kalibr's pinhole model has no skew and its radtan model no k3: exporting a rig whose
k3 (or skew) is not zero would silently change the lens model, so it is an error
unless ``lossy=True`` is passed (k3 and skew are then dropped and the projection
changes; the caller should say so).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from stereodist.errors import InputError, RigFileError
from stereodist.rig import Camera, StereoRig

M_PER_MM = 1e-3


def _cam_block(cam: Camera, index: int, *, lossy: bool) -> dict[str, Any]:
    which = "left" if index == 0 else "right"
    d = cam.dist
    if d.size > 5:
        raise InputError(
            f"{which} camera: Kalibr's radtan model has 4 coefficients; this rig uses the "
            f"{cam.dist_model} model ({d.size} coefficients)"
        )
    k3 = float(d[4]) if d.size == 5 else 0.0
    if (k3 != 0.0 or cam.K[0, 1] != 0.0) and not lossy:
        raise InputError(
            f"{which} camera: Kalibr's pinhole-radtan model has no k3 and no skew, but this rig "
            f"has k3={k3:.6g}, skew={cam.K[0, 1]:.6g}; calibrate with k3 fixed at 0, or export "
            "with --lossy to drop them (the projection changes)"
        )
    return {
        "camera_model": "pinhole",
        "intrinsics": [cam.fx, cam.fy, cam.cx, cam.cy],
        "distortion_model": "radtan",
        "distortion_coeffs": [float(v) for v in d[:4]],
        "resolution": [int(cam.image_size[0]), int(cam.image_size[1])],
        "rostopic": f"/cam{index}/image_raw",
    }


def camchain_dict(rig: StereoRig, *, lossy: bool = False) -> dict[str, Any]:
    """The camchain mapping of ``rig`` (``T_cn_cnm1`` in metres)."""
    cam0 = _cam_block(rig.left, 0, lossy=lossy)
    cam1 = _cam_block(rig.right, 1, lossy=lossy)
    cam0["cam_overlaps"] = [1]
    cam1["cam_overlaps"] = [0]
    T = np.eye(4)
    T[:3, :3] = rig.R
    T[:3, 3] = rig.T * M_PER_MM
    cam1["T_cn_cnm1"] = [[float(v) for v in row] for row in T]
    return {"cam0": cam0, "cam1": cam1}


def write_kalibr(rig: StereoRig, path: str | Path, *, lossy: bool = False) -> Path:
    """Write ``rig`` as a Kalibr camchain YAML file; return its path."""
    import yaml

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = camchain_dict(rig, lossy=lossy)

    class _Dumper(yaml.SafeDumper):
        pass

    def _float(dumper: yaml.SafeDumper, value: float) -> yaml.Node:
        return dumper.represent_scalar("tag:yaml.org,2002:float", repr(value))

    _Dumper.add_representer(float, _float)
    text = yaml.dump(doc, Dumper=_Dumper, default_flow_style=None, sort_keys=False)
    from stereodist import fileio

    fileio.write_text(path, text)
    return path


def _floats(block: dict[str, Any], key: str, n: int, src: str, cam: str) -> np.ndarray:
    if key not in block:
        raise RigFileError(src, f"{cam}: missing {key!r}")
    try:
        a = np.asarray(block[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise RigFileError(src, f"{cam}.{key} is not a list of numbers") from None
    if a.size != n:
        raise RigFileError(src, f"{cam}.{key} has {a.size} values, expected {n}")
    if not np.all(np.isfinite(a)):
        raise RigFileError(src, f"{cam}.{key} contains NaN or infinity")
    return a


def _camera(block: Any, src: str, cam: str) -> Camera:
    if not isinstance(block, dict):
        raise RigFileError(src, f"missing camera block {cam!r}")
    if block.get("camera_model") != "pinhole":
        raise RigFileError(
            src, f"{cam}: camera_model {block.get('camera_model')!r} not supported (pinhole)"
        )
    if block.get("distortion_model") not in ("radtan", "none"):
        raise RigFileError(
            src,
            f"{cam}: distortion_model {block.get('distortion_model')!r} not supported "
            "(radtan; equidistant/fov/omni are different lens models)",
        )
    fu, fv, pu, pv = _floats(block, "intrinsics", 4, src, cam)
    if block.get("distortion_model") == "none":
        d = np.zeros(4)
    else:
        d = _floats(block, "distortion_coeffs", 4, src, cam)
    w, h = _floats(block, "resolution", 2, src, cam)
    K = np.array([[fu, 0.0, pu], [0.0, fv, pv], [0.0, 0.0, 1.0]])
    try:
        # radtan (k1 k2 r1 r2) is OpenCV's 5-coefficient model with k3 = 0
        return Camera(K=K, dist=np.concatenate([d, [0.0]]), image_size=(int(w), int(h)))
    except InputError as exc:
        raise RigFileError(src, f"{cam}: {exc}") from None


def read_kalibr(path: str | Path) -> StereoRig:
    """Read a Kalibr camchain YAML (cam0 = left, cam1 = right); RigFileError on problems."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise RigFileError(path, "no such file")
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8", errors="replace"))
    except yaml.YAMLError as exc:
        raise RigFileError(path, f"not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(doc, dict):
        raise RigFileError(path, "not a Kalibr camchain mapping (expected cam0, cam1)")
    left = _camera(doc.get("cam0"), str(path), "cam0")
    right = _camera(doc.get("cam1"), str(path), "cam1")
    T4 = doc["cam1"].get("T_cn_cnm1")
    if T4 is None:
        raise RigFileError(path, "cam1: missing 'T_cn_cnm1' (the cam0 -> cam1 transform)")
    try:
        T4 = np.asarray(T4, dtype=np.float64)
    except (TypeError, ValueError):
        raise RigFileError(path, "cam1.T_cn_cnm1 is not a 4x4 matrix of numbers") from None
    if T4.shape != (4, 4) or not np.allclose(T4[3], [0, 0, 0, 1]):
        raise RigFileError(
            path, f"cam1.T_cn_cnm1 must be 4x4 with last row [0 0 0 1], got shape {T4.shape}"
        )
    extra = sorted(k for k in doc if k not in ("cam0", "cam1"))
    meta: dict[str, Any] = {
        "source": "kalibr camchain",
        "rostopics": [doc["cam0"].get("rostopic"), doc["cam1"].get("rostopic")],
    }
    if extra:
        meta["ignored_cameras"] = extra
    try:
        return StereoRig(left=left, right=right, R=T4[:3, :3], T=T4[:3, 3] / M_PER_MM, meta=meta)
    except InputError as exc:
        raise RigFileError(path, str(exc)) from None
