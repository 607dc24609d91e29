"""The face models' two runtimes (OpenCV's dnn, LiteRT) give the same face.

The same model files run by either must give the same detection and landmarks: the
speed of LiteRT is only worth having if nothing downstream can tell which ran. The
bound, 0.01 raw px, is ~1/200 of the model's own per-view error (2.2 crop px, ~4 raw px
at this crop size) and far below the 0.3 px of a lip match; the two runtimes' float32
kernels differ by rounding (measured 2e-4 px). Needs the face models (CI installs
them) and LiteRT for the comparison (skipped without it).
"""

from __future__ import annotations

import numpy as np
import pytest

from stereodist.errors import InputError
from stereodist.models import MODELS, check_file, models_dir
from stereodist.targets.face_landmarks import (
    RUNTIME_ENV,
    FaceModels,
    choose_runtime,
    litert_available,
)

pytestmark = pytest.mark.skipif(
    any(check_file(models_dir() / m.name, m) is not None for m in MODELS.values()),
    reason=f"face models not installed in {models_dir()}: run 'stereodist models install'",
)
pytest.importorskip("skimage", reason="scikit-image (the astronaut face photo) not installed")


@pytest.fixture(scope="module")
def pair():
    from stereodist.bench.face_mouth import FaceScene, render_face
    from stereodist.sim import seed_rig

    return render_face(seed_rig(), FaceScene((20.0, 10.0, 140.0), yaw_deg=15.0))


def test_choose_runtime_names_and_refusals(monkeypatch):
    monkeypatch.delenv(RUNTIME_ENV, raising=False)
    assert choose_runtime("opencv") == "opencv"
    assert choose_runtime() == ("litert" if litert_available() else "opencv")
    monkeypatch.setenv(RUNTIME_ENV, "opencv")
    assert choose_runtime() == "opencv"
    monkeypatch.setenv(RUNTIME_ENV, "tensorflow")
    with pytest.raises(InputError, match=r"\$STEREODIST_FACE_RUNTIME 'tensorflow'"):
        choose_runtime()
    with pytest.raises(InputError, match="runtime 'onnx'"):
        choose_runtime("onnx")
    if not litert_available():
        with pytest.raises(InputError, match="ai_edge_litert is not installed"):
            choose_runtime("litert")


@pytest.mark.skipif(not litert_available(), reason="LiteRT (ai-edge-litert) not installed")
def test_litert_and_opencv_give_the_same_face(pair, capfd):
    capfd.readouterr()
    lite = FaceModels(runtime="litert")
    # LiteRT's one INFO line on its first interpreter does not reach stderr
    assert "XNNPACK" not in capfd.readouterr().err
    cv = FaceModels(runtime="opencv")
    assert (lite.runtime, cv.runtime) == ("litert", "opencv")
    for img in pair:
        a, b = cv.detect(img), lite.detect(img)
        assert a is not None and b is not None
        assert abs(a.cx - b.cx) < 0.01 and abs(a.cy - b.cy) < 0.01
        assert abs(a.size - b.size) < 0.01 and abs(a.roll - b.roll) < 1e-5
        pa, fa = cv.landmarks(img, a)
        pb, fb = lite.landmarks(img, a)
        assert pa.shape == pb.shape == (468, 2)
        assert fa > 0.9 and abs(fa - fb) < 1e-4
        assert float(np.abs(pa - pb).max()) < 0.01
        # a wrong crop (half the face off it) moves the landmarks in both alike
        from stereodist.targets.face_landmarks import FaceCrop

        off = FaceCrop(a.cx + 0.3 * a.size, a.cy, a.size, a.roll)
        qa, _ = cv.landmarks(img, off)
        qb, _ = lite.landmarks(img, off)
        assert float(np.abs(qa - qb).max()) < 0.01
        assert float(np.abs(qa - pa).max()) > 1.0  # (the comparison is not vacuous)


def test_models_list_names_the_runtime(monkeypatch, capsys):
    from stereodist.cli.main import main

    monkeypatch.setenv(RUNTIME_ENV, "opencv")
    assert main(["models", "list"]) == 0
    assert capsys.readouterr().out.splitlines()[-1].startswith("runtime: OpenCV dnn")
    monkeypatch.setenv(RUNTIME_ENV, "nonsense")
    assert main(["models", "list"]) == 1
    assert "STEREODIST_FACE_RUNTIME 'nonsense'" in capsys.readouterr().err
