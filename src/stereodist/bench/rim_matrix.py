"""The cup-rim matrix (issue 17): per cup appearance, how the rim measurement fares.

For every look (``stereodist.sim.looks``: a catalogue name, ``random-N`` or a
``CupLook``) the simulator renders the drinking scene's clean approach (the 4 s from
80 mm to the lips at 15 fps, head still, MJPG quality 95: the scene of
``tests/live/test_drinking.py``, only the appearance changed) into ``cache_dir`` (one
directory per look's parameters, reused), and the **real path** measures it: the two
MJPG videos through the ``video:`` source (grey decoding, as ``live`` does) into
``MeasurementPipeline(rig_truth, "cup-rim[:R],fixed:MOUTH")``, MOUTH the mouth's rest
point (= the true mouth: the head is still). Each reading is compared with the
truth's ``distance_mm``.

Per look and per ``cup-rim`` / ``cup-rim:R`` (R the true radius) a row:

``valid_share``
    VALID pairs / pairs.
``worst_err_mm``, ``worst_err_sigma``
    the largest |error| of the VALID readings, and the largest |error| / σ.
``off_share``, ``off``
    the share (and the count) of VALID readings off by > 0.5 mm or > 4σ (the issue's bound).
``cold_right``, ``cold_none``, ``cold_wrong``
    whole-image search on cold starts: a new pipeline on one pair (frames spread over
    the approach), its cup-rim primitive against the true rim: right (centre and
    radius within 1 mm), none (no circle), wrong (a circle, not the rim);
    ``cold_wrong_valid``: of the wrong ones, how many were VALID;
    ``cold_next_valid``, ``cold_next_wrong_valid``: the same pipeline's next pair
    (tracked from the first sight): VALID, and VALID with a circle not the rim.
``ttc_share``
    of the VALID pairs closer than 30 mm (true distance), the share with a time to
    contact (``time_to_contact_s`` not null); ``ttc_pairs`` how many there were.
``radius_mm``
    the median radius of the VALID readings (an inner-edge fit shows here: R - wall).
``states``, ``reasons``
    the state string (V/D/I per pair) and the most frequent non-VALID reasons.

SYNOPSIS
    >>> from stereodist.bench.rim_matrix import rim_matrix
    >>> rows = rim_matrix(["white", "navy"], pairs=61, cache_dir="/tmp/rimcache")  # doctest: +SKIP
    >>> rows[0]["look"], rows[0]["radius_known"], rows[0]["valid_share"] > 0.9  # doctest: +SKIP
    ('white', False, True)
"""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from stereodist.errors import InputError

FPS = 15.0
PAIRS = 61  # t = 0 .. 4.0 s at 15 fps: the whole approach, 80 mm to the lips
QUALITY = 95
COLD_STARTS = 8
OFF_MM = 0.5
OFF_SIGMA = 4.0
TTC_NEAR_MM = 30.0
COLD_TOL_MM = 1.0
RENDER_VERSION = 1  # bump when the renderer's output for a look changes


def _still_scene(lk: Any):
    from stereodist.sim.drinking import DrinkingScene

    return DrinkingScene(head_motion_mm=(0, 0, 0), head_motion_deg=(0, 0, 0), look=lk)


def render_look(
    look: Any,
    cache_dir: str | Path,
    *,
    pairs: int = PAIRS,
    fps: float = FPS,
    quality: int = QUALITY,
    seed: int = 0,
    workers: int = 2,
    progress: bool = False,
    first: int = 0,
) -> Path:
    """The look's clean approach as MJPG videos + truth in ``cache_dir`` (rendered once:
    the directory is named by the look's name and a hash of every parameter of the
    render, and a look with the same parameters under another name reuses it: its
    truth.json then carries the first name; ``render_wall_s`` in its ``render.json`` is
    the time it took); ``first``: only the pairs from that one on (their images and
    truth as in the whole approach but for the MJPG coding of the first:
    ``sim.drinking.write_drinking``).

    RETURNED VALUE
        the directory (``left.avi``, ``right.avi``, ``truth.json``, ``rig_truth.yaml``,
        ``render.json``).
    """
    import hashlib

    from stereodist.sim.drinking import write_drinking
    from stereodist.sim.looks import look as look_of

    lk = look_of(look)
    scene = _still_scene(lk)
    key = {
        "look": lk.key(),
        "scene": {k: v for k, v in asdict(scene).items() if k != "look"},
        "pairs": pairs,
        "fps": fps,
        "quality": quality,
        "seed": seed,
        "version": RENDER_VERSION,
    }
    if first:
        key["first"] = first  # (the whole approach's key, as before)
    h = hashlib.sha1(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:12]
    out = Path(cache_dir) / f"{lk.name}-{h}"
    done = out / "render.json"
    if done.is_file():
        return out
    for other in sorted(Path(cache_dir).glob(f"*-{h}")):  # the same render under another name
        if (other / "render.json").is_file():
            return other
    t0, c0 = time.perf_counter(), time.process_time()
    write_drinking(
        out,
        pairs,
        scene=scene,
        fps=fps,
        quality=quality,
        seed=seed,
        workers=workers,
        progress=progress,
        first=first,
    )
    info = {
        "look": lk.to_dict(),
        "key": key,
        "render_wall_s": time.perf_counter() - t0,
        "render_cpu_s_main": time.process_time() - c0,
        "workers": workers,
    }
    done.write_text(json.dumps(info, indent=1))
    return out


def _pipeline(rig: Any, targets: str):
    from stereodist.live.pipeline import MeasurementPipeline

    return MeasurementPipeline(rig, targets)


def _read_pairs(root: Path, decode: str) -> list[Any]:
    from stereodist.sources.video import VideoPairSource

    src = VideoPairSource(root / "left.avi", root / "right.avi", decode=decode)
    with src:
        return list(src)


def rendered_pairs(
    look: Any, cache_dir: str | Path, *, pairs: int = PAIRS, decode: str = "grey", first: int = 0
) -> tuple[list[Any], dict[str, Any], Path]:
    """The look's approach as the ``video:`` source delivers it (rendered once into
    ``cache_dir`` by :func:`render_look`): ``(frame pairs, truth.json as a dict, the
    directory)``; ``decode``: ``"grey"`` (what ``live`` decodes for cup-rim) or
    ``"bgr"``. For a detector's tests on single pairs: ``pairs[k].left`` / ``.right``
    with ``truth["frames"][k]["rim"]``; ``first``: from that pair of the approach on
    (``pairs[0]`` is it)."""
    root = render_look(look, cache_dir, pairs=pairs, first=first)
    truth = json.loads((root / "truth.json").read_text())
    return _read_pairs(root, decode), truth, root


def _rim_entry(msg: dict) -> dict | None:
    for t in msg.get("targets", []):
        if t.get("kind") == "cup-rim":
            return t
    return None


def approach_rows(
    look: Any,
    cache_dir: str | Path,
    *,
    pairs: int = PAIRS,
    specs: Sequence[str] = ("cup-rim", "cup-rim:40"),
    first: int = 0,
) -> dict[str, list[tuple[dict, dict, dict]]]:
    """The look's approach (:func:`rendered_pairs`, grey) measured by a fresh pipeline
    per cup-rim spec in ``specs`` with the scene's resting mouth as the fixed point:
    per spec, per pair ``(message, the cup-rim entry's primitive ({} when none), the
    pair's truth frame)``; ``first``: the approach from that pair on (a cold start
    there). For the detector's approach tests."""
    frames, truth, root = rendered_pairs(look, cache_dir, pairs=pairs, first=first)
    from stereodist.rigio.opencv import read_rig

    rig = read_rig(root / "rig_truth.yaml")
    x, y, z = truth["mouth_rest_mm"]
    out: dict[str, list[tuple[dict, dict, dict]]] = {}
    for spec in specs:
        pipe = _pipeline(rig, f"{spec},fixed:{x:.4f},{y:.4f},{z:.4f}")
        rows = []
        for k, p in enumerate(frames):
            m = pipe.process(p)
            prim = (_rim_entry(m) or {}).get("primitive") or {}
            rows.append((m, prim, truth["frames"][k]))
        out[spec] = rows
    return out


def measure_look(
    root: str | Path,
    *,
    radius_known: bool = False,
    cold_starts: int = COLD_STARTS,
    pairs_cache: list | None = None,
) -> dict[str, Any]:
    """One matrix row from a rendered look directory (:func:`render_look`).

    ARGUMENTS
        root: the directory; radius_known: ``cup-rim:R`` (R the true radius) instead
            of ``cup-rim``; cold_starts: whole-image searches on frames spread over the
            approach; pairs_cache: the decoded pairs (to share them between runs).

    RETURNED VALUE
        dict (module docstring), plus ``per_pair``: ``[(state, error mm or None, σ mm
        or None, ttc s or None, true distance mm, the rim's ``lip`` and ``halves``
        extras, time_to_contact_reason)]``.
    """
    from stereodist.live.runner import auto_decode
    from stereodist.rigio.opencv import read_rig

    root = Path(root)
    truth = json.loads((root / "truth.json").read_text())
    rig = read_rig(root / "rig_truth.yaml")
    x, y, z = truth["mouth_rest_mm"]
    R = truth["frames"][0]["rim"]["radius_mm"]
    rim_spec = f"cup-rim:{R:g}" if radius_known else "cup-rim"
    targets = f"{rim_spec},fixed:{x:.4f},{y:.4f},{z:.4f}"
    pipe = _pipeline(rig, targets)
    pairs = pairs_cache if pairs_cache is not None else _read_pairs(root, auto_decode(pipe))
    frames = truth["frames"]
    n = min(len(pairs), truth["n_pairs"])
    per: list[tuple] = []
    reasons: Counter = Counter()
    radii = []
    c0 = time.process_time()
    for k in range(n):
        m = pipe.process(pairs[k])
        d_true = frames[k]["distance_mm"]
        st = m["state"]
        err = None if m["distance_mm"] is None else float(m["distance_mm"] - d_true)
        e = _rim_entry(m) or {}
        ex = e.get("extra") or {}
        ttc = m.get("time_to_contact_s")
        why = m.get("time_to_contact_reason")
        per.append((st, err, m.get("sigma_mm"), ttc, d_true, ex.get("lip"), ex.get("halves"), why))
        if st != "VALID":
            reasons.update(m["reasons"])
        else:
            if e.get("primitive"):
                radii.append(e["primitive"].get("radius_mm"))
    measure_cpu = time.process_time() - c0
    valid = [(p[1], p[2]) for p in per if p[0] == "VALID" and p[1] is not None]
    errs = np.array([abs(e) for e, _ in valid])
    ratio = np.array([abs(e) / s if s else np.inf for e, s in valid])
    off = int(np.sum((errs > OFF_MM) | (ratio > OFF_SIGMA))) if valid else 0
    near = [p for p in per if p[0] == "VALID" and p[4] < TTC_NEAR_MM]
    ttc = sum(1 for p in near if p[3] is not None)
    cold = cold_start_search(rig, targets, pairs, frames, cold_starts)
    return {
        "look": truth["scene"].get("look", {}).get("name", "white")
        if isinstance(truth["scene"].get("look"), dict)
        else "white",
        "radius_known": bool(radius_known),
        "targets": rim_spec,
        "pairs": n,
        "valid": len(valid),
        "valid_share": len(valid) / n if n else 0.0,
        "worst_err_mm": float(errs.max()) if valid else None,
        "worst_err_sigma": float(ratio.max()) if valid else None,
        "off": off,
        "off_share": off / len(valid) if valid else 0.0,
        **cold,
        "ttc_pairs": len(near),
        "ttc_share": ttc / len(near) if near else None,
        "radius_mm": float(np.median(radii)) if radii else None,
        "true_radius_mm": float(R),
        "states": "".join(p[0][0] for p in per),
        "reasons": [f"{r} ({c})" for r, c in reasons.most_common(3)],
        "measure_cpu_s": measure_cpu,
        "per_pair": per,
    }


def cold_start_search(
    rig: Any, targets: str, pairs: Sequence[Any], frames: Sequence[dict], n: int
) -> dict[str, Any]:
    """Whole-image searches: a new pipeline (cold: nothing tracked) on each of ``n``
    pairs spread over the sequence; its cup-rim primitive against the true rim; then
    the same pipeline on the next pair (tracked from that circle: the pair that may
    confirm a first sight, docs/cup-rim.md).

    RETURNED VALUE
        ``cold_starts``, ``cold_right`` (centre and radius within 1 mm), ``cold_none``
        (no circle), ``cold_wrong`` (a circle, not the rim), ``cold_wrong_valid``
        (wrong and VALID), ``cold_frames``; of the next pairs (``cold_next``: how many
        there were, none after the last pair): ``cold_next_valid`` (VALID),
        ``cold_next_wrong_valid`` (VALID with a circle not the rim).
    """
    idx = sorted({round(float(v)) for v in np.linspace(0, len(pairs) - 1, n)}) if n else []
    right = none = wrong = wrong_valid = 0
    n_next = next_valid = next_wrong_valid = 0

    def _wrong(m: dict, k: int) -> bool | None:
        e = _rim_entry(m)
        prim = e.get("primitive") if e else None
        if not prim or prim.get("centre_mm") is None:
            return None
        rim = frames[k]["rim"]
        dc = float(np.linalg.norm(np.subtract(prim["centre_mm"], rim["centre_mm"])))
        dr = abs(float(prim["radius_mm"]) - rim["radius_mm"])
        return not (dc <= COLD_TOL_MM and dr <= COLD_TOL_MM)

    for k in idx:
        pipe = _pipeline(rig, targets)
        m = pipe.process(pairs[k])
        w = _wrong(m, k)
        if w is None:
            none += 1
        elif w:
            wrong += 1
            wrong_valid += m["state"] == "VALID"
        else:
            right += 1
        if k + 1 < len(pairs):
            n_next += 1
            m2 = pipe.process(pairs[k + 1])
            if m2["state"] == "VALID":
                next_valid += 1
                next_wrong_valid += bool(_wrong(m2, k + 1))
    return {
        "cold_starts": len(idx),
        "cold_right": right,
        "cold_none": none,
        "cold_wrong": wrong,
        "cold_wrong_valid": wrong_valid,
        "cold_frames": idx,
        "cold_next": n_next,
        "cold_next_valid": next_valid,
        "cold_next_wrong_valid": next_wrong_valid,
    }


def rim_matrix(
    looks: Sequence[Any] | None = None,
    *,
    pairs: int = PAIRS,
    radius_known: bool | Sequence[bool] = (False, True),
    cache_dir: str | Path = "/tmp/stereodist_rim_matrix",
    cold_starts: int = COLD_STARTS,
    workers: int = 2,
    progress: bool | Callable[[str], None] = False,
) -> list[dict[str, Any]]:
    """The matrix: one row per look and per ``radius_known`` (module docstring).

    ARGUMENTS
        looks: catalogue names, ``random-N`` or CupLooks (default:
            ``sim.looks.FIRST_LOOKS``); pairs: pairs of the approach (61 at 15 fps is
            all of it; fewer: its first part); radius_known: False (``cup-rim``),
            True (``cup-rim:R``) or both; cache_dir: renders (reused); cold_starts:
            whole-image searches per row; workers: render processes; progress: a tqdm
            bar (True) or a callable given one line per finished row.

    RETURNED VALUE
        list of row dicts (:func:`measure_look`), in the order of ``looks`` x
        ``radius_known``; each also has ``render_dir`` and ``render_wall_s``.
    """
    from stereodist.live.runner import auto_decode
    from stereodist.sim.looks import FIRST_LOOKS
    from stereodist.sim.looks import look as look_of

    names = list(looks) if looks is not None else list(FIRST_LOOKS)
    if not names:
        raise InputError("rim_matrix: no looks given")
    if pairs < 2:
        raise InputError(f"rim_matrix: pairs must be >= 2, got {pairs}")
    flags = [radius_known] if isinstance(radius_known, bool) else list(radius_known)
    lks = [look_of(n) for n in names]  # unknown names fail before any render
    bar = None
    if progress is True:
        from tqdm import tqdm

        bar = tqdm(total=len(lks) * len(flags), unit="row", desc="rim matrix")
    rows = []
    for lk in lks:
        root = render_look(lk, cache_dir, pairs=pairs, workers=workers)
        info = json.loads((root / "render.json").read_text())
        cache: list | None = None
        for flag in flags:
            if cache is None:
                from stereodist.rigio.opencv import read_rig

                rig = read_rig(root / "rig_truth.yaml")
                cache = _read_pairs(root, auto_decode(_pipeline(rig, "cup-rim,fixed:0,0,100")))
            row = measure_look(root, radius_known=flag, cold_starts=cold_starts, pairs_cache=cache)
            row["look"] = lk.name
            row["render_dir"] = str(root)
            row["render_wall_s"] = info.get("render_wall_s")
            rows.append(row)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(lk.name)
            elif callable(progress):
                progress(format_row(row))
    if bar is not None:
        bar.close()
    return rows


_SHORT = (
    (r"rim: \d+% of the rim visible \(gap \d+°\), centre σ [\d.]+ mm", "rim: partial arc"),
    (r"recovering: clean pair \d+ of \d+ after '(\w+)'", r"recovering after '\1'"),
    (r"rim: fit residual [\d.]+ px", "rim: fit residual"),
    (r"rim: only \d+% of the rim visible in a view", "rim: too little of the rim"),
    (r"pairing: .* since pair \d+ .*", "pairing: views mis-paired"),
    (r"rim: first sight \(.*", "rim: first sight"),
    (r"rim: the edges are not one circle: .*", "rim: not one circle"),
    (r"rim: the near and far halves of the rim disagree .*", "rim: halves disagree"),
    (r"rim: this cup's near and far halves disagreed: .*", "rim: halves disagreed before"),
    (r"rim: the near half's edges are another edge .*", "rim: far half only"),
)


def short_reasons(reasons: Sequence[str], n: int = 2) -> list[str]:
    """The ``"reason (count)"`` strings of a row with their numbers generalised
    ("rim: 57% of the rim visible (gap 125°), centre σ 0.17 mm" -> "rim: partial arc")
    and merged, most frequent first."""
    import re

    c: Counter = Counter()
    for r in reasons:
        m = re.match(r"^(.*) \((\d+)\)$", r)
        text, k = (m.group(1), int(m.group(2))) if m else (r, 1)
        for pat, rep in _SHORT:
            text = re.sub(pat, rep, text)
        c[text] += k
    return [f"{t} ({k})" for t, k in c.most_common(n)]


def _f(v: Any, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def format_row(r: dict[str, Any]) -> str:
    """One Markdown table row of a matrix row (:data:`TABLE_HEADER`'s columns)."""
    return (
        f"| {r['look']} | {r['targets']} | {r['valid']}/{r['pairs']} ({100 * r['valid_share']:.0f} %) "
        f"| {_f(r['worst_err_mm'], '.2f')} | {_f(r['worst_err_sigma'], '.1f')} "
        f"| {r['off']} ({100 * r['off_share']:.0f} %) "
        f"| {r['cold_right']}/{r['cold_none']}/{r['cold_wrong']}"
        + (f" ({r['cold_wrong_valid']} VALID)" if r["cold_wrong_valid"] else "")
        + (
            f" [next {r['cold_next_valid']} VALID, {r['cold_next_wrong_valid']} wrong]"
            if "cold_next" in r
            else ""
        )
        + f" | {_f(r['ttc_share'] if r['ttc_share'] is None else 100 * r['ttc_share'], '.0f')}"
        + (f" % of {r['ttc_pairs']}" if r["ttc_share"] is not None else "")
        + f" | {_f(r['radius_mm'], '.2f')} | {'; '.join(short_reasons(r['reasons'])) or '-'} |"
    )


TABLE_HEADER = (
    "| look | targets | VALID | worst VALID err mm | worst err/σ | VALID off > 0.5 mm or 4σ "
    "| cold starts right/none/wrong | TTC < 30 mm | radius mm | main non-VALID reasons |\n"
    "|---|---|---|---|---|---|---|---|---|---|"
)


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """The matrix as a Markdown table."""
    return "\n".join([TABLE_HEADER, *(format_row(r) for r in rows)])


def summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The matrix's totals against issue 17's "Done when" (docs/rim-matrix.md): over
    the opaque rows (a look not ``transparent``) the VALID readings off by > 0.5 mm or
    4σ and the rows VALID on < 80 % of the approach; over all rows the cold starts
    right, wrong and VALID, the next pairs VALID and wrong, the clear rows' off
    readings, time to contact on the VALID pairs closer than 30 mm; the white rows.

    RETURNED VALUE
        dict of counts (``rows``, ``opaque_rows``, ``off_opaque``, ``low_rows`` (list of
        (look, targets, valid, pairs)), ``off_clear``, ``cold``, ``cold_right``,
        ``cold_wrong_valid``, ``cold_next``, ``cold_next_valid``,
        ``cold_next_wrong_valid``, ``ttc``, ``ttc_pairs``, ``white`` (list of (targets,
        valid, pairs, worst mm)))."""
    from stereodist.sim.looks import look as look_of

    out: dict[str, Any] = {
        "rows": len(rows),
        "opaque_rows": 0,
        "off_opaque": 0,
        "low_rows": [],
        "off_clear": 0,
        "white": [],
    }
    for k in (
        "cold",
        "cold_right",
        "cold_wrong_valid",
        "cold_next",
        "cold_next_valid",
        "cold_next_wrong_valid",
        "ttc",
        "ttc_pairs",
    ):
        out[k] = 0
    for r in rows:
        clear = bool(look_of(r["look"]).transparent)
        if clear:
            out["off_clear"] += r["off"]
        else:
            out["opaque_rows"] += 1
            out["off_opaque"] += r["off"]
            if r["valid_share"] < 0.8:
                out["low_rows"].append((r["look"], r["targets"], r["valid"], r["pairs"]))
        out["cold"] += r["cold_starts"]
        out["cold_right"] += r["cold_right"]
        out["cold_wrong_valid"] += r["cold_wrong_valid"]
        for k in ("cold_next", "cold_next_valid", "cold_next_wrong_valid"):
            out[k] += r.get(k, 0)
        out["ttc_pairs"] += r["ttc_pairs"]
        out["ttc"] += round((r["ttc_share"] or 0.0) * r["ttc_pairs"])
        if r["look"] == "white":
            out["white"].append((r["targets"], r["valid"], r["pairs"], r["worst_err_mm"]))
    return out


def format_summary(s: dict[str, Any]) -> str:
    """:func:`summary` as Markdown bullets."""

    def pct(a: int, b: int) -> str:
        return f"{a}/{b} ({100 * a / b:.0f} %)" if b else "-"

    low = ", ".join(f"{lk} {t} {v}/{n}" for lk, t, v, n in s["low_rows"]) or "none"
    white = ", ".join(
        f"{t} {v}/{n} VALID, worst {'-' if w is None else f'{w:.2f}'} mm"
        for t, v, n, w in s["white"]
    )
    return "\n".join(
        [
            f"* **VALID and off by > 0.5 mm or 4σ**: {s['off_opaque']} readings on the"
            f" {s['opaque_rows']} opaque rows; the clear cups' rows: {s['off_clear']}.",
            f"* **VALID on < 80 % of the approach**: {len(s['low_rows'])} of the"
            f" {s['opaque_rows']} opaque rows ({low}).",
            f"* **Cold starts right**: {pct(s['cold_right'], s['cold'])}; wrong and VALID:"
            f" {s['cold_wrong_valid']}; the pair after (tracked from the first sight):"
            f" {s['cold_next_valid']} of {s['cold_next']} VALID,"
            f" {s['cold_next_wrong_valid']} of them with a wrong circle.",
            f"* **Time to contact** on the VALID pairs closer than 30 mm:"
            f" {pct(s['ttc'], s['ttc_pairs'])}.",
            f"* **White cup**: {white or '-'}.",
        ]
    )
