"""MediaPipe's face detector and landmark model run by OpenCV's dnn, and face crops.

The two Apache-2.0 models of :mod:`stereodist.models` (``face_detection_short_range``:
BlazeFace; ``face_landmark``: FaceMesh, 468 points on a 192x192 crop) read with
``cv2.dnn.readNetFromTFLite``, not the mediapipe runtime. A :class:`FaceCrop` is the
square, rolled region the landmark model looks at (MediaPipe's ROI: 1.5 x the face's
box). :meth:`FaceModels.detect` finds the most confident face of a view;
:meth:`FaceModels.search` tries harder where BlazeFace gives up (a face larger than
the image, close and tilted: square crops over the image at a few sizes, the best
face presence wins).

**The runtime** (:data:`RUNTIMES`): the same model files run either by LiteRT
(``ai_edge_litert``, Google's TFLite runtime with its XNNPACK CPU kernels, Apache-2.0,
from PyPI) when it is installed, or by OpenCV's dnn. Same landmarks within 1e-4 crop
px (``tests/targets/test_face_landmarks.py``); the landmark model's forward pass takes
0.8 ms with LiteRT against 2.1-2.3 ms with OpenCV on one core of this machine (docs/
mouth.md, "Speed"). ``FaceModels(runtime=...)`` or ``$STEREODIST_FACE_RUNTIME``
(``auto``, ``litert``, ``opencv``) chooses; ``auto`` takes LiteRT when it imports.
Both run on one thread.

SYNOPSIS
    >>> len(ANCHORS), LM_SIZE
    (896, 192)
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

EYE_RIGHT, EYE_LEFT = 33, 263  # outer eye corners (the person's right is image-left)
LM_SIZE = 192
DET_SIZE = 128
CROP_SCALE = 1.5  # MediaPipe's face ROI: 1.5 x the face box, square


def _anchors() -> NDArray[np.float64]:
    """(896, 2) BlazeFace short-range anchor centres (normalised): strides 8 (2 per
    cell) and 16 (6 per cell), offset 0.5, fixed size."""
    out = []
    for stride, per in ((8, 2), (16, 6)):
        g = DET_SIZE // stride
        for y in range(g):
            for x in range(g):
                out += [((x + 0.5) / g, (y + 0.5) / g)] * per
    return np.array(out)


ANCHORS = _anchors()


@dataclass(frozen=True)
class FaceCrop:
    """A square face crop in a raw view: centre (x, y) px, side px, roll (rad; the
    angle of the eye line right eye -> left eye, counter-clockwise as displayed)."""

    cx: float
    cy: float
    size: float
    roll: float

    def affine(self) -> NDArray[np.float64]:
        """(2, 3) affine map raw pixel -> crop pixel (LM_SIZE square, roll removed)."""
        s = LM_SIZE / self.size
        c, n = math.cos(self.roll) * s, math.sin(self.roll) * s
        # rotate by +roll (undo the counter-clockwise eye line) about the centre
        M = np.array([[c, -n, 0.0], [n, c, 0.0]])
        M[:, 2] = np.array([LM_SIZE / 2, LM_SIZE / 2]) - M[:, :2] @ [self.cx, self.cy]
        return M


def _sigmoid(x: NDArray) -> NDArray:
    return 1.0 / (1.0 + np.exp(-np.clip(x, -60, 60)))


def crop_from_points(pts: NDArray[np.float64], left_eye: Any, right_eye: Any) -> FaceCrop:
    """MediaPipe's ROI from landmarks: roll from the outer eye corners, the bounding
    box of ``pts`` (N, 2) in the rolled frame, 1.5x, square."""
    d = np.asarray(left_eye, float) - np.asarray(right_eye, float)
    roll = math.atan2(-d[1], d[0])
    c, s = math.cos(roll), math.sin(roll)
    R = np.array([[c, -s], [s, c]])  # raw -> rolled (level eyes)
    q = np.ascontiguousarray((pts @ R.T).T)  # (2, N): a row's min is ~10x a column's speed
    lo, hi = q.min(1), q.max(1)
    centre = R.T @ (0.5 * (lo + hi))
    return FaceCrop(float(centre[0]), float(centre[1]), float(max(hi - lo) * CROP_SCALE), roll)


RUNTIMES = ("auto", "litert", "opencv")
RUNTIME_ENV = "STEREODIST_FACE_RUNTIME"


def litert_available() -> bool:
    """Whether LiteRT (``ai_edge_litert``) imports."""
    try:
        from ai_edge_litert.interpreter import Interpreter  # noqa: F401
    except ImportError:
        return False
    return True


def choose_runtime(runtime: str | None = None) -> str:
    """``"litert"`` or ``"opencv"``: ``runtime`` (else ``$STEREODIST_FACE_RUNTIME``,
    else ``auto``); ``auto`` is LiteRT when it imports. Raises InputError for an
    unknown name or ``litert`` without the package."""
    from stereodist.errors import InputError

    name = runtime or os.environ.get(RUNTIME_ENV) or "auto"
    if name not in RUNTIMES:
        src = "runtime" if runtime else f"${RUNTIME_ENV}"
        raise InputError(f"{src} {name!r}: the face models' runtime is one of {RUNTIMES}")
    if name == "auto":
        return "litert" if litert_available() else "opencv"
    if name == "litert" and not litert_available():
        raise InputError(
            "face models' runtime 'litert' asked for, but ai_edge_litert is not installed"
            " (pip install ai-edge-litert)"
        )
    return name


class _OpenCVNet:
    """A TFLite model run by OpenCV's dnn: ``run(image, size, scale, mean)`` -> its
    outputs by name (``blobFromImage``: resized, RGB, ``(x - mean) * scale``, NCHW)."""

    def __init__(self, path: str) -> None:
        self.net = cv2.dnn.readNetFromTFLite(path)
        self.names = list(self.net.getUnconnectedOutLayersNames())

    def run(
        self, image: NDArray[np.uint8], size: int, scale: float, mean: float
    ) -> dict[str, NDArray[np.float32]]:
        blob = cv2.dnn.blobFromImage(image, scale, (size, size), (mean, mean, mean), swapRB=True)
        self.net.setInput(blob)
        return dict(zip(self.names, self.net.forward(self.names), strict=True))


_litert_built = False  # LiteRT prints one INFO line when its first interpreter is built


@contextmanager
def _stderr_silenced(silence: bool) -> Iterator[None]:
    """File descriptor 2 pointed at /dev/null meanwhile (when ``silence``)."""
    try:
        saved = os.dup(2) if silence else -1
    except OSError:  # no stderr to silence
        saved = -1
    if saved < 0:
        yield
        return
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        sys.stderr.flush()  # (what Python holds goes out before, not into /dev/null)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


class _LiteRTNet:
    """The same model run by LiteRT (XNNPACK, one thread): the same ``run`` (NHWC)."""

    def __init__(self, path: str) -> None:
        global _litert_built
        from ai_edge_litert.interpreter import Interpreter

        # "INFO: Created TensorFlow Lite XNNPACK delegate for CPU." goes to stderr on
        # the first interpreter's allocation (a TFLite log with no switch): library
        # code does not print, so stderr is silenced for that moment only
        with _stderr_silenced(not _litert_built):
            self.it = Interpreter(model_path=path, num_threads=1)
            self.it.allocate_tensors()
        _litert_built = True
        inp = self.it.get_input_details()[0]
        self.input = int(inp["index"])
        self.input_size = int(inp["shape"][1])
        self.outputs = {d["name"]: int(d["index"]) for d in self.it.get_output_details()}

    def run(
        self, image: NDArray[np.uint8], size: int, scale: float, mean: float
    ) -> dict[str, NDArray[np.float32]]:
        if image.shape[0] != size or image.shape[1] != size:
            image = cv2.resize(image, (size, size), interpolation=cv2.INTER_LINEAR)
        # BGR -> RGB, (x - mean) * scale in float32, as blobFromImage does, written
        # into the input tensor itself (its view is dropped before invoke, which
        # refuses to run while one is held)
        rgb = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
        x = self.it.tensor(self.input)()[0]
        if mean:
            np.subtract(rgb, np.float32(mean), out=x, dtype=np.float32)
            x *= np.float32(scale)
        else:
            np.multiply(rgb, np.float32(scale), out=x, dtype=np.float32)
        del x
        self.it.invoke()
        return {n: self.it.get_tensor(i) for n, i in self.outputs.items()}


class FaceModels:
    """The two networks, loaded once (``models_dir``: the model folder; ``runtime``:
    one of :data:`RUNTIMES`, default ``$STEREODIST_FACE_RUNTIME`` or ``auto``)."""

    def __init__(self, models_dir: str | None = None, *, runtime: str | None = None) -> None:
        from stereodist.models import model_path

        self.runtime = choose_runtime(runtime)
        net = _LiteRTNet if self.runtime == "litert" else _OpenCVNet
        self.detector = net(str(model_path("face_detection_short_range.tflite", models_dir)))
        self.landmarker = net(str(model_path("face_landmark.tflite", models_dir)))

    def detect(self, image: NDArray[np.uint8], *, min_score: float = 0.5) -> FaceCrop | None:
        """The most confident face of a raw BGR view as a landmark crop, or None."""
        h, w = image.shape[:2]
        side = max(h, w)
        ox, oy = (side - w) / 2, (side - h) / 2
        sq = cv2.copyMakeBorder(
            image,
            int(oy),
            side - h - int(oy),
            int(ox),
            side - w - int(ox),
            cv2.BORDER_CONSTANT,
            value=(0, 0, 0),
        )
        outs = self.detector.run(sq, DET_SIZE, 1 / 127.5, 127.5)
        reg = outs["regressors"].reshape(-1, 16)
        score = _sigmoid(outs["classificators"].reshape(-1))
        i = int(np.argmax(score))
        if score[i] < min_score:
            return None
        # score-weighted mean of the anchors overlapping the best (MediaPipe's weighted NMS)
        boxes = reg[:, :4] / DET_SIZE
        cen = boxes[:, :2] + ANCHORS
        near = (np.abs(cen - cen[i]) < 0.5 * boxes[i, 2:4]).all(1) & (score >= min_score)
        wgt = score[near] / score[near].sum()
        r = (reg[near] / DET_SIZE + np.tile(ANCHORS[near], 8) * ANCHOR_MASK) * wgt[:, None]
        r = r.sum(0) * side
        cxy = r[:2] - [ox, oy]
        wh = r[2:4]
        kp = r[4:].reshape(6, 2) - [ox, oy]
        d = kp[1] - kp[0]  # right eye (image-left) -> left eye
        roll = math.atan2(-d[1], d[0])
        return FaceCrop(float(cxy[0]), float(cxy[1]), float(max(wh) * CROP_SCALE), roll)

    def landmarks(
        self, image: NDArray[np.uint8], crop: FaceCrop
    ) -> tuple[NDArray[np.float64], float]:
        """(468, 2) raw pixel landmarks on ``crop`` and the face presence (0-1)."""
        M = crop.affine()
        patch = cv2.warpAffine(
            image, M, (LM_SIZE, LM_SIZE), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        outs = list(self.landmarker.run(patch, LM_SIZE, 1 / 255.0, 0.0).values())
        lm = next(o for o in outs if o.size == 468 * 3).reshape(468, 3)[:, :2].astype(np.float64)
        flag = next(o for o in outs if o.size == 1)
        Minv = cv2.invertAffineTransform(M)
        raw = lm @ Minv[:, :2].T + Minv[:, 2]
        return raw, float(_sigmoid(flag.reshape(-1))[0])

    def search(
        self,
        image: NDArray[np.uint8],
        *,
        hint: FaceCrop | None = None,
        min_presence: float = 0.5,
    ) -> FaceCrop | None:
        """A face the detector missed (larger than the image, close and tilted): the
        landmark model on square crops of 1.0, 1.4 and 1.9 x the image's height centred
        on the image (and on ``hint``, the other view's crop, when given), each refined
        twice by the crop its landmarks give; the first whose refinement settles
        (size within 10 %, presence >= ``min_presence``) wins, else None."""
        h, w = image.shape[:2]
        starts = [] if hint is None else [hint]
        starts += [FaceCrop(w / 2, h / 2, k * h, 0.0) for k in (1.4, 1.0, 1.9)]
        for c in starts:
            pts, pres = self.landmarks(image, c)
            if pres < min_presence:
                continue
            c1 = crop_from_points(pts, pts[EYE_LEFT], pts[EYE_RIGHT])
            pts, pres = self.landmarks(image, c1)
            c2 = crop_from_points(pts, pts[EYE_LEFT], pts[EYE_RIGHT])
            if pres >= min_presence and abs(c2.size / c1.size - 1) < 0.1:
                return c2
        return None


# the anchor centre is added to the box centre and to each keypoint, not to w, h
ANCHOR_MASK = np.array([1, 1, 0, 0] + [1, 1] * 6, np.float64)


def crop_from_landmarks(pts: NDArray[np.float64]) -> FaceCrop:
    """:func:`crop_from_points` of 468 landmarks (eyes: :data:`EYE_LEFT`, :data:`EYE_RIGHT`)."""
    return crop_from_points(pts, pts[EYE_LEFT], pts[EYE_RIGHT])


def project_rectified(
    stereo: Any, X: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(3,) point in frame L -> its (2,) rectified left and right pixels (OpenCV's P1
    and P2 both project points of the rectified *left* frame ``R1 @ x_L``)."""
    r = stereo.rect
    h = np.append(r.R1 @ X, 1.0)
    a, b = r.P1 @ h, r.P2 @ h
    return a[:2] / a[2], b[:2] / b[2]
