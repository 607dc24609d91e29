"""stereodist.models: the missing-model error, install from a wheel, corruption caught."""

from __future__ import annotations

import zipfile

import pytest

from stereodist.cli.main import main
from stereodist.models import (
    MODELS,
    ModelError,
    ModelMissingError,
    check_file,
    install,
    model_path,
    models_dir,
)


def test_missing_models_name_the_command(tmp_path, monkeypatch):
    monkeypatch.setenv("STEREODIST_MODELS", str(tmp_path / "none"))
    assert models_dir() == tmp_path / "none"
    with pytest.raises(ModelMissingError, match="stereodist models install"):
        model_path("face_landmark.tflite")
    # the target itself fails with the same one-line reason (no traceback from the CLI)
    from stereodist.targets.face_mouth import FaceMouthTarget

    with pytest.raises(ModelMissingError, match="stereodist models install"):
        FaceMouthTarget.from_spec(None)
    assert main(["models", "list"]) == 1


def test_a_corrupt_file_is_not_used(tmp_path):
    m = MODELS["face_landmark.tflite"]
    (tmp_path / m.name).write_bytes(b"x" * m.size)  # right size, wrong bytes
    assert check_file(tmp_path / m.name, m) == "sha256 differs"
    with pytest.raises(ModelError, match="sha256 differs"):
        model_path(m.name, tmp_path)


def test_a_wheel_without_the_right_files_is_refused(tmp_path):
    whl = tmp_path / "mediapipe-0.10.21-cp311-cp311-manylinux_2_28_x86_64.whl"
    with zipfile.ZipFile(whl, "w") as z:
        for m in MODELS.values():
            z.writestr(m.member, b"not a model")
    with pytest.raises(ModelError, match="bytes / sha256"):
        install(tmp_path / "models", wheel=whl)
    assert not any((tmp_path / "models").glob("*.tflite"))


def test_install_extracts_and_verifies(tmp_path):
    """From a wheel holding the real files (copied from the installed models; skipped
    when they are not installed: this test does not download)."""
    src = models_dir()
    if any(check_file(src / m.name, m) is not None for m in MODELS.values()):
        pytest.skip(f"face models not installed in {src}: run 'stereodist models install'")
    whl = tmp_path / "mp.whl"
    with zipfile.ZipFile(whl, "w") as z:
        for m in MODELS.values():
            z.write(src / m.name, m.member)
    paths = install(tmp_path / "models", wheel=whl)
    assert [p.name for p in paths] == list(MODELS)
    assert all(check_file(p, MODELS[p.name]) is None for p in paths)
