"""The drinking scene measured end to end and compared with the simulator's truth.

Used by ``stereodist demo`` (its drinking step) and its test. The sequence is
``sim.drinking.write_drinking`` (the cup approaching the lips, MJPG videos + exact
truth); it is read back by the real ``video:`` source and measured by the live runner
(``live.runner.run_live``) with the ``cup-rim`` target and a taught ``fixed:`` mouth.
Each message is compared with the distance from the true rim to the *taught point's
true position* (what a fixed mouth measures; with the head still that is also where
the mouth is, up to how the point was taught), and, for the plot, with the distance to
the true mouth.

SYNOPSIS
    >>> rows = compare_with_truth(truth, msgs, taught_truth_mm)            # doctest: +SKIP
    >>> s = summarize(rows); s["valid_share"], s["max_abs_error_mm"]       # doctest: +SKIP
    >>> plot_drinking(rows, "demo_drinking.png")                           # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["DrinkingRow", "compare_with_truth", "measure_video", "plot_drinking", "summarize"]

STATE_COLOURS = {"VALID": "tab:green", "DEGRADED": "tab:orange", "INVALID": "tab:red"}


@dataclass(frozen=True)
class DrinkingRow:
    """One pair: ``t_s``; ``truth_mm`` (rim to the taught point's true position),
    ``mouth_truth_mm`` (rim to the true mouth); the message's ``state``,
    ``distance_mm`` and ``sigma_mm`` (None when not measured); ``faults`` active (kinds)."""

    frame: int
    t_s: float
    truth_mm: float
    mouth_truth_mm: float
    state: str
    distance_mm: float | None
    sigma_mm: float | None
    reasons: tuple[str, ...]
    faults: tuple[str, ...]

    @property
    def error_mm(self) -> float | None:
        return None if self.distance_mm is None else self.distance_mm - self.truth_mm


def measure_video(
    video_dir: str | Path,
    rig: Any,
    targets: str,
    *,
    jsonl: str | Path | None = None,
    stale_ms: float = 5000.0,
) -> list[dict[str, Any]]:
    """Run the live runner on ``video_dir/left.avi,right.avi`` (the ``video:`` source).

    ARGUMENTS
        rig: the calibrated :class:`~stereodist.rig.StereoRig`. targets: ``--targets``.
        jsonl: also write the JSON lines there. stale_ms: the watchdog's deadline (a
            file replay has none in truth; a loaded machine would otherwise report
            ``stale`` while a full search runs).

    RETURNED VALUE
        the messages, one per pair (end-of-stream ``stopped`` messages left out).
    """
    from stereodist.live.runner import run_live
    from stereodist.live.safety import SafetyConfig
    from stereodist.sources import open_source

    d = Path(video_dir)
    msgs: list[dict[str, Any]] = []
    pubs = []
    if jsonl is not None:
        from stereodist.outputs.jsonl import JsonLinesPublisher

        pubs.append(JsonLinesPublisher(Path(jsonl)))
    src = open_source(f"video:{d / 'left.avi'},{d / 'right.avi'}")
    try:
        run_live(
            src,
            rig,
            targets,
            publishers=pubs,
            safety=SafetyConfig(stale_after_ms=stale_ms),
            on_message=msgs.append,
        )
    finally:
        src.close()
        for p in pubs:
            p.close()
    return [m for m in msgs if not any(r.startswith("stopped") for r in m["reasons"])]


def compare_with_truth(
    truth: dict[str, Any], msgs: Sequence[dict[str, Any]], taught_truth_mm: ArrayLike
) -> list[DrinkingRow]:
    """One :class:`DrinkingRow` per measured pair of a ``sim_drinking/1`` ``truth``.

    ``taught_truth_mm`` (3,): the true position (mm, L) of the taught point (for a point
    taught by ``teach mouth`` on ``sim.teach``: its ``disc_mean_mm``). Pairs are matched
    by ``frame``; the truth of a pair is its left image's.
    """
    from stereodist.geometry.primitives import point_circle_distance

    p = np.asarray(taught_truth_mm, np.float64)
    frames = truth["frames"]
    rows = []
    for m in msgs:
        k = m.get("frame")
        if not isinstance(k, int) or not 0 <= k < len(frames):
            continue
        f = frames[k]
        rim = f["rim"]
        d, _ = point_circle_distance(
            p, np.asarray(rim["centre_mm"]), np.asarray(rim["normal"]), rim["radius_mm"]
        )
        rows.append(
            DrinkingRow(
                frame=k,
                t_s=float(f["t_s"]),
                truth_mm=float(d),
                mouth_truth_mm=float(f["distance_mm"]),
                state=m["state"],
                distance_mm=m.get("distance_mm"),
                sigma_mm=m.get("sigma_mm"),
                reasons=tuple(m["reasons"]),
                faults=tuple(x["kind"] for x in f["faults"]),
            )
        )
    return rows


def summarize(rows: Sequence[DrinkingRow]) -> dict[str, Any]:
    """Pairs, VALID share (all pairs, and pairs without a fault), the largest |error|
    and |error|/σ of VALID readings, the σ range, the states string (V/D/I per pair)
    and the INVALID reasons (by prefix)."""
    valid = [r for r in rows if r.state == "VALID"]
    clean = [r for r in rows if not r.faults]
    # a VALID reading has an error against the truth
    errs = (
        np.array([abs(e) for r in valid if (e := r.error_mm) is not None]) if valid else np.zeros(0)
    )
    sig = np.array([r.sigma_mm for r in valid]) if valid else np.zeros(0)
    reasons: dict[str, int] = {}
    for r in rows:
        if r.state == "INVALID":
            for text in r.reasons:
                key = text.split(":")[0]
                reasons[key] = reasons.get(key, 0) + 1
    return {
        "pairs": len(rows),
        "valid": len(valid),
        "valid_share": len(valid) / len(rows) if rows else 0.0,
        "clean_pairs": len(clean),
        "clean_valid_share": (
            sum(r.state == "VALID" for r in clean) / len(clean) if clean else float("nan")
        ),
        "max_abs_error_mm": float(errs.max()) if len(errs) else None,
        "mean_abs_error_mm": float(errs.mean()) if len(errs) else None,
        "max_error_over_sigma": float((errs / sig).max()) if len(errs) else None,
        "sigma_min_mm": float(sig.min()) if len(sig) else None,
        "sigma_max_mm": float(sig.max()) if len(sig) else None,
        "truth_range_mm": (max(r.truth_mm for r in rows), min(r.truth_mm for r in rows)),
        "states": "".join(r.state[0] for r in rows),
        "invalid_reasons": reasons,
    }


def plot_drinking(rows: Sequence[DrinkingRow], path: str | Path, *, title: str = "") -> Path:
    """Distance vs time: the measurement with its ±2σ band, the truth (rim to the
    taught point, and rim to the mouth when it differs), and the state as a coloured
    strip under the curves; lower panel: the error of VALID readings with ±2σ."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from stereodist import fileio

    t = np.array([r.t_s for r in rows])
    truth = np.array([r.truth_mm for r in rows])
    mouth = np.array([r.mouth_truth_mm for r in rows])
    d = np.array([np.nan if r.distance_mm is None else r.distance_mm for r in rows])
    s = np.array([np.nan if r.sigma_mm is None else r.sigma_mm for r in rows])
    fig, (ax, ax2) = plt.subplots(
        2, 1, figsize=(8, 5.6), sharex=True, gridspec_kw={"height_ratios": [3, 1.4]}
    )
    ax.fill_between(t, d - 2 * s, d + 2 * s, color="tab:blue", alpha=0.25, lw=0, label="±2σ")
    ax.plot(t, d, ".-", color="tab:blue", lw=1, ms=3, label="measured (cup-rim to taught mouth)")
    ax.plot(t, truth, "-", color="k", lw=0.8, label="truth (rim to the taught point)")
    if np.max(np.abs(mouth - truth)) > 0.05:
        ax.plot(t, mouth, "--", color="0.4", lw=0.8, label="truth (rim to the mouth)")
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.1
    y0 = -0.06 * max(float(np.nanmax(truth)), 1.0)
    for r in rows:
        ax.add_patch(
            plt.Rectangle(
                (r.t_s - dt / 2, y0 * 1.6),
                dt,
                -y0,
                color=STATE_COLOURS.get(r.state, "0.5"),
                lw=0,
            )
        )
    for name, c in STATE_COLOURS.items():
        ax.plot([], [], "s", color=c, label=name)
    ax.set_ylim(y0 * 1.8, None)
    ax.set_ylabel("rim to mouth (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    if title:
        ax.set_title(title, fontsize=9)
    v = np.array([r.state == "VALID" for r in rows])
    e = d - truth
    ax2.axhspan(-0.5, 0.5, color="tab:green", alpha=0.1, label="±0.5 mm")
    ax2.fill_between(t, -2 * s, 2 * s, color="tab:blue", alpha=0.2, lw=0, label="±2σ")
    ax2.plot(t[v], e[v], ".", color="tab:blue", ms=4, label="error (VALID)")
    ax2.plot(t[~v], e[~v], "x", color="0.5", ms=3, label="error (not VALID)")
    ax2.axhline(0, color="k", lw=0.6)
    ax2.set_ylabel("error (mm)")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7, ncol=4, loc="lower left")
    fig.tight_layout()
    p = Path(path)
    with fileio.atomic_path(p) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return p
