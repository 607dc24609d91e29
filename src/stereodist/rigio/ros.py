"""ROS camera_info YAML files (``left.yaml`` / ``right.yaml``) and the calibration tarball.

This is the layout ROS's ``camera_calibration`` (image_pipeline) writes for a stereo
pair: one camera_info YAML per camera::

    image_width: 640
    image_height: 480
    camera_name: narrow_stereo/left
    camera_matrix: {rows: 3, cols: 3, data: [fx, 0, cx, 0, fy, cy, 0, 0, 1]}
    distortion_model: plumb_bob            # 5 coefficients; rational_polynomial: 8
    distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}
    rectification_matrix: {rows: 3, cols: 3, data: [...]}   # R1 (left) / R2 (right)
    projection_matrix: {rows: 3, cols: 4, data: [...]}      # P1 (left) / P2 (right)

and ``calibrationdata.tar.gz`` holding ``left.yaml``, ``right.yaml``, ``ost.txt`` (the
same parameters in the old INI-like "oST version 5.0" text) and the calibration images
``left-0000.png``, ``right-0000.png``, ... (a monocular calibration writes ``ost.yaml``
instead of the two YAML files).

Units (the one foreign unit in this format): camera_info follows ROS REP 103, so the
translation column of the right camera's projection matrix is in **metres**:
``P2[0, 3] = -fx' * B`` with the baseline ``B`` in metres (``stereo_image_proc`` turns
disparities into metres with it). We convert to and from millimetres here and nowhere
else.

The stereo extrinsics are not stored explicitly; they follow from the rectification:
``x_L' = R1 x_L``, ``x_R' = R2 x_R`` and ``x_R' = x_L' + t'`` with
``t' = inv(P2[:, :3]) @ P2[:, 3]``, hence ``R = R2^T R1`` and ``T = R2^T t'``.
"""

from __future__ import annotations

import io
import tarfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stereodist import fileio
from stereodist.errors import InputError, RigFileError
from stereodist.rig import Camera, Rectification, StereoRig

M_PER_MM = 1e-3
ROS_DIST_MODELS = {5: "plumb_bob", 8: "rational_polynomial"}
TARBALL_NAME = "calibrationdata.tar.gz"


@dataclass(frozen=True)
class CameraInfo:
    """One camera_info file: the camera, its rectification R (3, 3), projection P (3, 4).

    ``P`` is in stereodist units (its translation column in mm, not ROS's metres).
    """

    camera: Camera
    R: NDArray[np.float64]
    P: NDArray[np.float64]
    name: str = ""


# ---------------------------------------------------------------------------------------
# rectification helpers (pure)


def q_from_projections(P1: NDArray[np.float64], P2: NDArray[np.float64]) -> NDArray[np.float64]:
    """Disparity-to-depth matrix of a horizontal rectified pair, as cv2.stereoRectify builds it.

    ARGUMENTS
        P1, P2: (3, 4) rectified projections (translation column in mm).

    RETURNED VALUE
        (4, 4) ``Q`` with ``Q @ (x, y, d, 1)`` homogeneous 3D in the rectified left frame (mm).
    """
    f, cx1, cy = P1[0, 0], P1[0, 2], P1[1, 2]
    tx = P2[0, 3] / P2[0, 0]  # = -baseline (mm)
    return np.array(
        [
            [1.0, 0.0, 0.0, -cx1],
            [0.0, 1.0, 0.0, -cy],
            [0.0, 0.0, 0.0, f],
            [0.0, 0.0, -1.0 / tx, (cx1 - P2[0, 2]) / tx],
        ]
    )


def extrinsics_from_rectification(
    R1: NDArray[np.float64], R2: NDArray[np.float64], P2: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(R (3, 3), T (3,) mm) of ``x_R = R x_L + T`` from R1, R2 (3, 3) and P2 (3, 4, mm)."""
    t_rect = np.linalg.solve(P2[:, :3], P2[:, 3])
    return R2.T @ R1, R2.T @ t_rect


def _uncropped_rectification(rig: StereoRig) -> Rectification:
    """The rig's own rectification if it covers the raw image, else Bouguet's with alpha 0.

    camera_info has no crop: P must refer to the raw image size (ROS's calibrator uses
    ``cv2.stereoRectify`` with alpha 0 and CALIB_ZERO_DISPARITY, as here).
    """
    rect = rig.rectification
    if (
        rect is not None
        and rect.method == "bouguet"
        and rect.crop is None
        and rect.scale == 1.0
        and rect.image_size == rig.image_size
    ):
        return rect
    from stereodist.geometry.rectification import bouguet

    return bouguet(rig)


# ---------------------------------------------------------------------------------------
# writing


def _fmt(values: NDArray[np.float64]) -> str:
    return "[" + ", ".join(repr(float(v)) for v in np.ravel(values)) + "]"


def _ros_dist(camera: Camera, which: str) -> NDArray[np.float64]:
    d = camera.dist
    if d.size == 4:
        return np.concatenate([d, [0.0]])  # plumb_bob has 5; k3 = 0 is the same model
    if d.size not in ROS_DIST_MODELS:
        raise InputError(
            f"{which} camera: ROS camera_info supports 5 (plumb_bob) or 8 "
            f"(rational_polynomial) distortion coefficients, this rig has {d.size}"
        )
    return d


def camera_info_yaml(info: CameraInfo, *, which: str = "camera") -> str:
    """The camera_info YAML text of ``info`` (P's translation written in metres)."""
    cam = info.camera
    d = _ros_dist(cam, which)
    P = np.array(info.P, dtype=np.float64)
    P[:, 3] *= M_PER_MM
    lines = [
        f"image_width: {cam.image_size[0]}",
        f"image_height: {cam.image_size[1]}",
        f"camera_name: {info.name}",
        "camera_matrix:",
        "  rows: 3",
        "  cols: 3",
        f"  data: {_fmt(cam.K)}",
        f"distortion_model: {ROS_DIST_MODELS[d.size]}",
        "distortion_coefficients:",
        "  rows: 1",
        f"  cols: {d.size}",
        f"  data: {_fmt(d)}",
        "rectification_matrix:",
        "  rows: 3",
        "  cols: 3",
        f"  data: {_fmt(info.R)}",
        "projection_matrix:",
        "  rows: 3",
        "  cols: 4",
        f"  data: {_fmt(P)}",
        "",
    ]
    return "\n".join(lines)


def _ost_section(name: str, info: CameraInfo) -> str:
    P = np.array(info.P, dtype=np.float64)
    P[:, 3] *= M_PER_MM
    d = _ros_dist(info.camera, name)

    def rows(m: NDArray[np.float64]) -> list[str]:
        return [" ".join(f"{v:.8f}" for v in row) for row in np.atleast_2d(m)]

    return "\n".join(
        [
            "# oST version 5.0 parameters",
            "",
            "",
            "[image]",
            "",
            "width",
            str(info.camera.image_size[0]),
            "",
            "height",
            str(info.camera.image_size[1]),
            "",
            f"[{name}]",
            "",
            "camera matrix",
            *rows(info.camera.K),
            "",
            "distortion",
            *rows(d),
            "",
            "rectification",
            *rows(info.R),
            "",
            "projection",
            *rows(P),
            "",
            "",
        ]
    )


def rig_camera_infos(rig: StereoRig, *, name: str = "stereodist") -> tuple[CameraInfo, CameraInfo]:
    """The left and right :class:`CameraInfo` of a rig (rectification as in the tarball)."""
    rect = _uncropped_rectification(rig)
    return (
        CameraInfo(camera=rig.left, R=rect.R1, P=rect.P1, name=f"{name}/left"),
        CameraInfo(camera=rig.right, R=rect.R2, P=rect.P2, name=f"{name}/right"),
    )


def write_ros(
    rig: StereoRig,
    out_dir: str | Path,
    *,
    name: str = "stereodist",
    tarball: bool = True,
    images: Sequence[tuple[bytes, bytes]] = (),
) -> list[Path]:
    """Write ``left.yaml``, ``right.yaml``, ``ost.txt`` and ``calibrationdata.tar.gz``.

    ARGUMENTS
        rig: the rig. Its rectification is used if it covers the raw image (no crop,
            no resize); otherwise Bouguet's rectification with alpha 0 is computed, as
            ROS's calibrator does.
        out_dir: directory (created).
        name: camera name prefix; the files say ``<name>/left`` and ``<name>/right``.
        tarball: also write the tarball (the layout camera_calibration saves).
        images: optional PNG-encoded (left, right) pairs stored in the tarball as
            ``left-%04d.png`` / ``right-%04d.png``.

    RETURNED VALUE
        The paths written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    left, right = rig_camera_infos(rig, name=name)
    texts = {
        "left.yaml": camera_info_yaml(left, which="left"),
        "right.yaml": camera_info_yaml(right, which="right"),
        "ost.txt": _ost_section(left.name, left) + _ost_section(right.name, right),
    }
    written = []
    for fname, text in texts.items():
        p = out / fname
        fileio.write_text(p, text)
        written.append(p)
    if tarball:
        tpath = out / TARBALL_NAME
        with fileio.atomic_path(tpath) as tmp, tarfile.open(tmp, "w:gz") as tf:
            members: list[tuple[str, bytes]] = []
            for i, (lpng, rpng) in enumerate(images):
                members.append((f"left-{i:04d}.png", lpng))
                members.append((f"right-{i:04d}.png", rpng))
            members += [(k, v.encode("utf-8")) for k, v in texts.items()]
            for mname, data in members:
                ti = tarfile.TarInfo(mname)
                ti.size = len(data)
                ti.mtime = int(time.time())
                ti.uname = "calibrator"
                tf.addfile(ti, io.BytesIO(data))
        written.append(tpath)
    return written


# ---------------------------------------------------------------------------------------
# reading


def _matrix_node(doc: dict[str, Any], key: str, shape: tuple[int, int], src: str) -> np.ndarray:
    node = doc.get(key)
    if not isinstance(node, dict) or "data" not in node:
        raise RigFileError(src, f"missing or malformed {key!r} (expected rows, cols, data)")
    try:
        data = np.asarray(node["data"], dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise RigFileError(src, f"{key}.data is not a list of numbers") from None
    rows, cols = node.get("rows", shape[0]), node.get("cols", shape[1])
    if shape[0] and (rows, cols) != shape:
        raise RigFileError(src, f"{key} is {rows}x{cols}, expected {shape[0]}x{shape[1]}")
    if data.size != rows * cols:
        raise RigFileError(src, f"{key} has {data.size} values for {rows}x{cols}")
    if not np.all(np.isfinite(data)):
        raise RigFileError(src, f"{key} contains NaN or infinity")
    return data.reshape(rows, cols)


def parse_camera_info(text: str, src: str) -> CameraInfo:
    """Parse camera_info YAML text; ``src`` names the file in errors."""
    import yaml

    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RigFileError(src, f"not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(doc, dict):
        raise RigFileError(src, "not a camera_info YAML mapping")
    for key in ("image_width", "image_height"):
        if not isinstance(doc.get(key), int):
            raise RigFileError(src, f"missing or non-integer {key!r}")
    model = doc.get("distortion_model")
    K = _matrix_node(doc, "camera_matrix", (3, 3), src)
    D = _matrix_node(doc, "distortion_coefficients", (0, 0), src).ravel()
    expected = {v: k for k, v in ROS_DIST_MODELS.items()}
    if model not in expected:
        raise RigFileError(
            src,
            f"distortion_model {model!r} is not supported (plumb_bob or rational_polynomial)",
        )
    if D.size != expected[model]:
        raise RigFileError(
            src, f"distortion_model {model} needs {expected[model]} coefficients, got {D.size}"
        )
    R = _matrix_node(doc, "rectification_matrix", (3, 3), src)
    P = _matrix_node(doc, "projection_matrix", (3, 4), src)
    P[:, 3] /= M_PER_MM
    try:
        cam = Camera(K=K, dist=D, image_size=(doc["image_width"], doc["image_height"]))
    except InputError as exc:
        raise RigFileError(src, str(exc)) from None
    return CameraInfo(camera=cam, R=R, P=P, name=str(doc.get("camera_name") or ""))


def read_camera_info(path: str | Path) -> CameraInfo:
    """Read one camera_info YAML file; RigFileError names the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise RigFileError(path, "no such file")
    return parse_camera_info(path.read_text(encoding="utf-8", errors="replace"), str(path))


def rig_from_camera_infos(left: CameraInfo, right: CameraInfo, *, src: str) -> StereoRig:
    """Build the rig (extrinsics and attached rectification) from two camera_info files."""
    if abs(right.P[0, 3]) <= abs(right.P[1, 3]) or right.P[0, 3] == 0:
        raise RigFileError(
            src,
            "right projection_matrix has no horizontal baseline (P[0,3] = -fx*B is 0 or "
            "smaller than P[1,3]); not a horizontal stereo pair",
        )
    R, T = extrinsics_from_rectification(left.R, right.R, right.P)
    try:
        rect = Rectification(
            R1=left.R,
            R2=right.R,
            P1=left.P,
            P2=right.P,
            Q=q_from_projections(left.P, right.P),
            image_size=left.camera.image_size,
        )
        return StereoRig(
            left=left.camera,
            right=right.camera,
            R=R,
            T=T,
            rectification=rect,
            meta={"source": "ros camera_info", "camera_names": [left.name, right.name]},
        )
    except InputError as exc:
        raise RigFileError(src, str(exc)) from None


def read_ros(paths: Sequence[str | Path] | str | Path) -> StereoRig:
    """Read a stereo rig from ROS camera_info files.

    ARGUMENTS
        paths: ``(left.yaml, right.yaml)``; or one directory holding both; or one
            ``calibrationdata.tar.gz``.

    RETURNED VALUE
        The rig, with its rectification (R1, R2, P1, P2 and the Q they imply) attached.
    """
    if isinstance(paths, str | Path):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if len(paths) == 2:
        left, right = read_camera_info(paths[0]), read_camera_info(paths[1])
        return rig_from_camera_infos(left, right, src=f"{paths[0]}, {paths[1]}")
    if len(paths) != 1:
        raise InputError(
            f"ROS import needs left.yaml and right.yaml, a directory or a tarball; "
            f"got {len(paths)} paths"
        )
    p = paths[0]
    if p.is_dir():
        return read_ros([p / "left.yaml", p / "right.yaml"])
    if not p.is_file():
        raise RigFileError(p, "no such file or directory")
    both = (
        "ROS camera_info is one file per camera: give both, left first "
        "(left.yaml right.yaml), their directory, or calibrationdata.tar.gz"
    )
    if p.suffix.lower() in (".yaml", ".yml", ".ini", ".txt") or not tarfile.is_tarfile(p):
        raise InputError(f"{p}: only one file given; {both}")
    try:
        with tarfile.open(p, "r:*") as tf:
            texts = {}
            for member in ("left.yaml", "right.yaml"):
                try:
                    f = tf.extractfile(member)
                except KeyError:
                    names = [n for n in tf.getnames() if n.endswith(".yaml")]
                    raise RigFileError(
                        p, f"tarball has no {member} (YAML files in it: {names or 'none'})"
                    ) from None
                if f is None:
                    raise RigFileError(p, f"{member} in the tarball is not a file")
                texts[member] = f.read().decode("utf-8", errors="replace")
    except tarfile.TarError as exc:
        raise RigFileError(p, f"not a readable tarball: {exc}") from None
    left = parse_camera_info(texts["left.yaml"], f"{p}:left.yaml")
    right = parse_camera_info(texts["right.yaml"], f"{p}:right.yaml")
    return rig_from_camera_infos(left, right, src=str(p))
