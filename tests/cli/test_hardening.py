"""Issue 11's "Found" list at the command line: each case is a test here.

Every failure must be one line on stderr (no traceback) with a useful message; pipes
closing early and stop signals are normal endings, not errors.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereodist.cli.main import main

REPO = Path(__file__).resolve().parents[2]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO / "src")}


def _one_line(code: int, err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code in (1, 2), (code, err)
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# -- usage errors: negative/zero counts, unquoted globs ---------------------------------
@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["live", "--source", "sim", "--max-pairs", "-3"], "--max-pairs: '-3' is not a positive"),
        (["live", "--source", "sim", "--max-pairs", "0"], "--max-pairs: '0' is not a positive"),
        (["live", "--source", "sim", "--duration", "-1"], "--duration: '-1' is not positive"),
        (["live", "--source", "sim", "--max-skew-ms", "nan"], "--max-skew-ms: 'nan'"),
        (["select", "-n", "-5", "--out", "o", "--inner", "9x6"], "-n: '-5' is not a positive"),
        (
            ["calibrate", "--left", "a", "--right", "b", "--square-mm", "0", "--out", "r.yaml"],
            "--square-mm: '0' is not positive",
        ),
        (["rectify", "--calib", "r.yaml", "--every-px", "0"], "--every-px: '0'"),
        (["pattern", "--advise", "--distance-mm", "-100"], "--distance-mm: '-100' is not positive"),
    ],
)
def test_meaningless_numbers_are_usage_errors(argv, needle, capsys):
    code, _, err = _run(argv, capsys)
    line = _one_line(code, err)
    assert code == 2 and needle in line, line
    assert "fill" not in line  # issue 11: the advice named an option that does not exist


def test_unquoted_glob_gets_a_hint_to_quote_it(tmp_path, capsys):
    files = []
    for k in range(3):
        f = tmp_path / f"left{k}.png"
        f.write_bytes(b"x")
        files.append(str(f))
    # what a shell makes of --left L/left*.png: the pattern expanded into file names
    argv = ["calibrate", "--left", *files, "--right", "r*.png", "--square-mm", "10"]
    code, _, err = _run([*argv, "--out", tmp_path / "rig.yaml"], capsys)
    line = _one_line(code, err)
    assert code == 2 and "unrecognized arguments" in line and "Quote it" in line
    assert "2 of them are existing files" in line


# -- input files -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("text", "needle"),
    [
        (
            "my calibration notes:\n  it went well\n   - mostly: [\n",
            "line 3: incorrect indentation",
        ),
        ("notes: calibrated on Monday\n", "none of the rig's nodes"),
        ("\x00\x01binary junk\xff\n", "not a rig file"),
    ],
)
def test_a_text_file_as_rig_is_our_message_not_opencvs(tmp_path, capsys, text, needle):
    txt = tmp_path / "notes.yaml"
    txt.write_bytes(text.encode("latin-1"))
    code, _, err = _run(["report", txt], capsys)
    line = _one_line(code, err)
    assert "not a rig file" in line and needle in line, line
    assert "persistence" not in line and ".cpp" not in line and "OpenCV(" not in line


def test_import_ros_with_one_file_says_both_are_needed(tmp_path, capsys):
    left = tmp_path / "left.yaml"
    left.write_text("image_width: 640\nimage_height: 480\n")
    code, _, err = _run(["import", "--format", "ros", left, "--out", tmp_path / "r.yaml"], capsys)
    line = _one_line(code, err)
    assert "only one file given" in line and "left.yaml right.yaml" in line
    assert not (tmp_path / "r.yaml").exists()


def test_five_left_three_right_images_is_said_so(tmp_path, capsys):
    img = np.full((48, 64, 3), 128, np.uint8)
    for side, n in (("L", 5), ("R", 3)):
        (tmp_path / side).mkdir()
        for k in range(n):
            cv2.imwrite(str(tmp_path / side / f"{k}.png"), img)
    rig = tmp_path / "rig.yaml"
    from stereodist.sim import seed_rig

    seed_rig().save(rig)
    spec = f"images:'{tmp_path}/L/*.png','{tmp_path}/R/*.png'"
    code, _, err = _run(["live", "--source", spec, "--calib", rig, "--quiet"], capsys)
    line = _one_line(code, err)
    assert "5 left images but 3 right images" in line


def test_wrong_inner_suggests_the_corner_count(shared_data, tmp_path, capsys):
    # Bouguet's board has 10x7 squares = 9x6 inner corners; --inner 10x7 is the usual
    # mistake: the message says what --inner counts and finds the board at 9x6
    src = shared_data / "opencv_stereo_chessboard"
    for side in ("left", "right"):
        for k in (1, 2):
            shutil.copy(src / f"{side}0{k}.jpg", tmp_path / f"{side}0{k}.jpg")
    argv = ["calibrate", "--left", f"{tmp_path}/left*.jpg", "--right", f"{tmp_path}/right*.jpg"]
    argv += ["--inner", "10x7", "--square-mm", "30", "--out", tmp_path / "rig.yaml"]
    code, _, err = _run([*argv, "--no-progress", "--workers", "1"], capsys)
    line = _one_line(code, err)
    assert "--inner counts the INNER corners" in line and "use --inner 9x6" in line
    assert not (tmp_path / "rig.yaml").exists()


# -- rectify --method hartley (the README promises it) ----------------------------------
def test_rectify_hartley_aligns_rows(tmp_path, capsys):
    from stereodist.boards import Chessboard
    from stereodist.calib.detect import detect_board
    from stereodist.sim import ChessboardTarget, Effects, pose_facing, render_pair, seed_rig

    rig = seed_rig(variant=2)
    rig.save(tmp_path / "rig.yaml")
    board = Chessboard((9, 6), 10.0)
    (tmp_path / "L").mkdir(), (tmp_path / "R").mkdir()
    poses = [((10, 0, 150), 0, 20), ((-25, 10, 170), 25, -10), ((20, -15, 140), -20, 15)]
    for k, (c, tx, ty) in enumerate(poses):
        pose = pose_facing(c, tilt_x_deg=tx, tilt_y_deg=ty, anchor_obj=(50.0, 35.0))
        pair = render_pair(rig, [(ChessboardTarget(board), pose)], effects=Effects.none())
        cv2.imwrite(str(tmp_path / f"L/left{k}.png"), pair.left)
        cv2.imwrite(str(tmp_path / f"R/right{k}.png"), pair.right)
    argv = ["rectify", "--calib", tmp_path / "rig.yaml", "--method", "hartley", "--inner", "9x6"]
    argv += ["--left", f"{tmp_path}/L/*.png", "--right", f"{tmp_path}/R/*.png"]
    code, out, err = _run([*argv, "--out", tmp_path / "out", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["method"] == "hartley" and json.loads(out)["calib"] is None
    # the input rig is untouched (Hartley is projective: no metric Q)
    from stereodist.rig import StereoRig

    assert StereoRig.load(tmp_path / "rig.yaml").rectification is None

    # rectified corners of each pair lie on the same rows, unlike the raw ones
    def dy(left: str, right: str) -> np.ndarray:
        out = []
        for k in range(3):
            dl = detect_board(cv2.imread(str(tmp_path / left.format(k))), board)
            dr = detect_board(cv2.imread(str(tmp_path / right.format(k))), board)
            out.append(dl.corners[:, 1] - dr.corners[:, 1])
        return np.concatenate(out)

    raw = dy("L/left{}.png", "R/right{}.png")
    rect = dy("out/rect_left{}.png", "out/rect_right{}.png")
    rms = float(np.sqrt(np.mean(rect**2)))
    print(
        f"raw |dy| max {np.abs(raw).max():.2f} px; Hartley rms {rms:.3f}, max {np.abs(rect).max():.2f} px"
    )
    # Hartley is fitted to these very corners (undistorted, F by RANSAC at 1 px), so the
    # rows agree to the corner noise of the resampled images: rms 0.3 px, max 1 px; the
    # raw images are off by many px (distortion + the rig's rotation)
    assert np.abs(raw).max() > 5.0 and rms < 0.3 and np.abs(rect).max() < 1.0


# -- pipes and signals (real processes) -------------------------------------------------
def _popen(argv, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "stereodist", *map(str, argv)],
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        **kw,
    )


def test_live_into_a_closed_pipe_exits_quietly_with_0():
    # `live ... --json-lines | head -1`: the reader closes the pipe; here it is closed
    # before the first line, so the first write fails for certain
    p = _popen(
        ["live", "--source", "sim:n_frames=3,effects=none", "--json-lines", "--quiet"],
        stdout=subprocess.PIPE,
    )
    p.stdout.close()
    err = p.stderr.read()
    assert p.wait(timeout=120) == 0, err
    assert "Traceback" not in err and "BrokenPipe" not in err and "Exception ignored" not in err
    assert "stopped: stdout closed" in err


def test_a_plain_command_into_a_closed_pipe_exits_quietly_with_0():
    p = _popen(["pattern", "--advise", "--distance-mm", "100"], stdout=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read()
    assert p.wait(timeout=60) == 0, err
    assert err == ""


def test_calibrate_into_a_closed_pipe_exits_quietly_and_writes_the_rig(shared_data, tmp_path):
    # `stereodist calibrate ... | head -2`
    src = shared_data / "opencv_stereo_chessboard"
    for side in ("left", "right"):
        for k in range(1, 10):  # 9 pairs: fewer than 8 is a 'redo' rig, not written
            shutil.copy(src / f"{side}0{k}.jpg", tmp_path / f"{side}0{k}.jpg")
    argv = ["calibrate", "--left", f"{tmp_path}/left*.jpg", "--right", f"{tmp_path}/right*.jpg"]
    argv += ["--inner", "9x6", "--square-mm", "30", "--out", tmp_path / "rig.yaml"]
    p = _popen([*argv, "--workers", "1"], stdout=subprocess.PIPE)
    p.stdout.close()
    err = p.stderr.read()
    assert p.wait(timeout=120) == 0, err
    assert err == ""
    from stereodist.rig import StereoRig

    # Bouguet's published baseline is 99.81 mm; 9 of his pairs give it within 0.5 mm
    assert abs(StereoRig.load(tmp_path / "rig.yaml").baseline_mm - 99.81) < 0.5


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_live_prints_its_summary_on_sigterm_and_ctrl_c(tmp_path, sig, code):
    out = tmp_path / "m.jsonl"
    # the simulator renders ~1-2 s per pair: the run is still going when the signal comes
    p = _popen(
        ["live", "--source", "sim:n_frames=50", "--json-lines", out, "--quiet"],
        stdout=subprocess.DEVNULL,
    )
    t0 = time.monotonic()
    while not (out.exists() and out.read_text().count("\n") >= 1):
        assert time.monotonic() - t0 < 60 and p.poll() is None
        time.sleep(0.1)
    p.send_signal(sig)
    err = p.stderr.read()
    assert p.wait(timeout=30) == code, err
    assert "Traceback" not in err
    summary = err.strip().splitlines()[-1]
    assert summary.startswith("stereodist live: ") and f"stopped: {sig.name}" in summary
    lines = out.read_text().splitlines()
    assert all(json.loads(line)["schema"] == "stereodist.measurement/1" for line in lines)
    assert f"{len(lines)} pairs in" in summary  # no half-written line, the count matches


def test_live_started_with_ctrl_c_ignored_keeps_it_ignored(tmp_path):
    # `nohup stereodist live ... &`: a Ctrl-C meant for the shell does not end the run;
    # SIGTERM still does, with its summary
    out = tmp_path / "m.jsonl"
    p = _popen(
        ["live", "--source", "sim:n_frames=50", "--json-lines", out, "--quiet"],
        stdout=subprocess.DEVNULL,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    t0 = time.monotonic()
    while not (out.exists() and out.read_text().count("\n") >= 1):
        assert time.monotonic() - t0 < 60 and p.poll() is None
        time.sleep(0.1)
    p.send_signal(signal.SIGINT)
    n = out.read_text().count("\n")
    while out.read_text().count("\n") < n + 2:  # two more pairs: it went on
        assert time.monotonic() - t0 < 120 and p.poll() is None, p.stderr.read()
        time.sleep(0.1)
    p.send_signal(signal.SIGTERM)
    err = p.stderr.read()
    assert p.wait(timeout=30) == 143, err
    assert "stopped: SIGTERM" in err.strip().splitlines()[-1]


# -- fps of a slow source ------------------------------------------------------------------
def test_fps_of_a_slow_source_is_reported():
    # issue 11: at ~1 pair/s the rate over a 1 s window never had 5 pairs: "0.0 fps"
    from stereodist.live.runner import _Rate

    rate = _Rate()
    got = [rate.tick(0.8 * k) for k in range(8)]
    assert got[:4] == [None] * 4  # not known yet (5 pairs needed)
    assert got[4:] == pytest.approx([1.25] * 4)  # 1 / 0.8 s, exactly


def test_status_line_shows_unknown_fps_as_dashes():
    import io

    from stereodist.cli.live import StatusLine

    buf = io.StringIO()
    line = StatusLine(buf, period_s=0.0)
    msg = {"frame": 1, "fps": None, "latency_ms": 2.0, "state": "VALID", "reasons": []}
    line({**msg, "distance_mm": 50.0})
    line({**msg, "fps": 0.55, "distance_mm": 50.0})
    first, second = buf.getvalue().splitlines()
    assert "-- fps" in first and "0.0 fps" not in first
    assert "0.6 fps" in second


def test_live_help_lists_source_options(capsys):
    code, out, _ = _run(["live", "--help"], capsys)
    assert code == 0
    for needle in ("n_frames=INT >= 1", "prerender=BOOL", "fps=FLOAT > 0", "exit: 0 when"):
        assert needle in out
