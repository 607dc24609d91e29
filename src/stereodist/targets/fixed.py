"""A taught fixed point: ``--targets fixed:X,Y,Z`` or ``--targets fixed:FILE.json``.

The cameras ride on the wearer's helmet, so the mouth is (nearly) a fixed point of the
rig frame L. This target is *image free*: it is never looked for in the images, its
observation carries the point (mm, frame L) and its covariance (mm²) on every pair.

Spec syntax (items after the first comma that are ``key=value`` are options):

- ``fixed:X,Y,Z`` — a typed point (mm, frame L); name ``fixed:X,Y,Z``. Its covariance
  is zero unless ``sigma=S`` (mm, isotropic) is given: a typed point is exact by
  definition, how far it is from the real mouth is the user's claim, not a measurement.
- ``fixed:FILE.json`` — a point taught by ``stereodist teach mouth`` (file format:
  docs/mouth.md, schema ``stereodist.taught_point/1``); name from the file (``mouth``).
- options: ``name=N`` (the target's name), ``sigma=S`` (typed points only),
  ``check=face`` (cross-check the point against the face-landmark mouth of
  :mod:`stereodist.targets.face_mouth` on every pair; see below), ``check_timeout=S``.

With ``check=face`` the landmark mouth is located each pair; when it is found and
trusted (its own flags empty) and differs from the taught point by more than
``CHECK_K`` times the combined σ along the difference, or lies outside their combined
± ellipsoid, or the taught point is off the lips' stereo depth along its own line of
sight (:func:`cross_check`), the observation gets the flag
``(DEGRADED, "mouth:<name>: ...")`` (the helmet slipped, or the head is not where it was
taught). A file with a lips record (``lips_record``: where face-mouth put the lips
against the taught point at teaching time, :mod:`stereodist.targets.lips_record`) is
checked in 3D instead: the live lips against the taught point plus the recorded offset
(``extra["check"]["test"]``: ``"lips record"``, else ``"along the normal"``). When the landmark mouth is unavailable (a cup over the lips, no face) the
taught point stands without a flag, for a while: the cross-check only speaks when it
can see, and says when it cannot. Once it has been unavailable for ``check_timeout_s``
(default :data:`CHECK_TIMEOUT_S`, 5 s of the source's clock; option
``check_timeout=S``) that is itself a reason, ``(DEGRADED, "mouth:<name>: face check
unavailable for 5 s (why)")``, until it sees again. ``extra["check"]`` carries the
verdict of the pair (``state``: ``agree`` / ``disagree`` / ``unavailable``,
``distance_mm``, ``sigma_mm``, ``why``) and the running record: ``available_share``
(the share of pairs so far where the check could speak), ``pairs``,
``unavailable_s`` (how long it has not). The face mouth's state fields
(``mouth_open_mm``, ``mouth_open_sigma_mm``, ``mouth_state``) go into the message.

Reason prefix of this module's flags: ``mouth:``.

SYNOPSIS
    >>> t = FixedTarget.from_spec("12.5,30,80")
    >>> t.names
    ('fixed:12.5,30,80',)
    >>> o = t.locate(None, None, None)[0]
    >>> o.image_free, o.xyz_mm.tolist(), float(o.cov_mm.trace())
    (True, [12.5, 30.0, 80.0], 0.0)
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stereodist.errors import DataFileError, InputError
from stereodist.fileio import check_header, read_json_object
from stereodist.targets.base import DEGRADED, ImageNeeds, Observation, Target, register
from stereodist.targets.lips_record import LipsRecord, record_check, separation

if TYPE_CHECKING:
    from stereodist.geometry.sparse_stereo import SparseStereo

SCHEMA = "stereodist.taught_point/1"
SCHEMA_NAME = SCHEMA.split("/")[0]
# The landmark mouth and the taught point disagree when they are more than CHECK_K
# combined σ apart (along their difference). 3 keeps false alarms rare (a Gaussian's
# 3σ tail is 0.3 %) while a 10 mm slip is far outside the head-on landmark ± (docs/mouth.md).
CHECK_K = 3.0
# ... or when the difference lies outside their combined covariance ellipsoid: the
# Mahalanobis distance beyond CHECK_K_3D, the χ² (3 degrees of freedom) quantile with
# the same tail as CHECK_K σ in one dimension (0.27 %: sqrt(14.16) = 3.76). The face's
# ± is thin across the face (stereo depth) and long along it (where the model puts
# the mouth): a slip across the face is caught there even when the σ along the
# difference is long. Over the face generator's 186 VALID readings the true mouth's
# Mahalanobis distance was at most 3.10 (median 0.47; docs/mouth.md)
CHECK_K_3D = 3.76
# ... or when the taught point is off the lips' surface along its own line of sight
# (:func:`line_of_sight_offset`) by more than CHECK_K of that offset's σ: the lips'
# matched depth (σ of the stereo match) and the face's tangent plane at the mouth,
# without the landmarks' ± along the face (where on the face the model puts the
# mouth moves the landmark mouth in that plane, not off it). A correct taught point
# stands in front of the lips by up to CHECK_RELIEF_MM (σ along the normal: the teaching
# disc sits on a card 1 mm in front of the lips, and is held there by hand); never
# behind them (a disc held at the lips touches their front, in front of where they
# meet): behind the lips the offset's σ has no relief term. The plane's tilt is
# known to CHECK_NORMAL_SIGMA_RAD (its error times the lever from the mouth); the ray
# must meet the plane at less than CHECK_MAX_GRAZING_DEG from its normal
CHECK_RELIEF_MM = 1.0
CHECK_NORMAL_SIGMA_RAD = 0.1
CHECK_MAX_GRAZING_DEG = 78.0
# the face check unavailable for this long (s, source clock) is itself a reason
CHECK_TIMEOUT_S = 5.0


class TaughtPointFileError(DataFileError):
    """A taught-point file is missing, not JSON, of another schema or malformed."""


@dataclass(frozen=True)
class TaughtPoint:
    """A point in frame L (mm) with its (3, 3) covariance (mm²) and how it was taught.

    name: the target name. taught: free-form facts of the teaching (method, time,
    target, pairs used, spread, ...; JSON-ready). rig: identity of the calibration it
    was taught with (``{"file", "sha256"}``) or None. lips: the face-mouth lips point
    against this point at teaching time (:mod:`stereodist.targets.lips_record`), or
    None (``check=face`` then checks along the lips' normal only).
    """

    xyz_mm: NDArray[np.float64]
    cov_mm: NDArray[np.float64]
    name: str = "mouth"
    taught: dict[str, Any] = field(default_factory=dict)
    rig: dict[str, Any] | None = None
    lips: LipsRecord | None = None

    def __post_init__(self) -> None:
        x = np.asarray(self.xyz_mm, np.float64).reshape(-1)
        c = np.asarray(self.cov_mm, np.float64)
        if x.shape != (3,) or not np.all(np.isfinite(x)):
            raise InputError(f"taught point: expected 3 finite coordinates, got {self.xyz_mm!r}")
        check_covariance(c, "taught point covariance")
        object.__setattr__(self, "xyz_mm", x)
        object.__setattr__(self, "cov_mm", 0.5 * (c + c.T))

    @property
    def sigma_mm(self) -> NDArray[np.float64]:
        """(3,) per-axis 1-σ (mm)."""
        return np.sqrt(np.clip(np.diag(self.cov_mm), 0, None))

    def to_json(self) -> dict[str, Any]:
        """The file's content (schema ``stereodist.taught_point/1``)."""
        doc = {
            "schema": SCHEMA,
            "units": "mm",
            "frame": "L",
            "name": self.name,
            "point_mm": [float(v) for v in self.xyz_mm],
            "cov_mm2": [[float(v) for v in row] for row in self.cov_mm],
            "sigma_mm": [round(float(v), 6) for v in self.sigma_mm],
            "taught": self.taught,
            "rig": self.rig,
        }
        if self.lips is not None:
            doc["lips_record"] = self.lips.to_json()
        return doc


def check_covariance(c: NDArray[np.float64], what: str) -> None:
    """Raise InputError unless ``c`` is a finite, symmetric, positive semi-definite (3, 3)."""
    if c.shape != (3, 3):
        raise InputError(f"{what}: expected a 3x3 matrix, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise InputError(f"{what}: contains NaN or infinity")
    scale = max(float(np.abs(c).max()), 1e-12)
    if not np.allclose(c, c.T, atol=1e-9 * scale + 1e-12):
        raise InputError(f"{what}: not symmetric")
    if np.linalg.eigvalsh(0.5 * (c + c.T)).min() < -1e-9 * scale:
        raise InputError(f"{what}: not positive semi-definite")


def file_sha256(path: str | Path) -> str:
    """Hex sha256 of a file's bytes (the calibration's identity in a taught-point file)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 16), b""):
            h.update(chunk)
    return h.hexdigest()


def numbers(v: Any, shape: tuple[int, ...], path: object, key: str) -> NDArray[np.float64]:
    try:
        a = np.array(v, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TaughtPointFileError(path, f"{key!r} must be numbers, got {v!r:.60}") from exc
    if a.shape != shape:
        want = "x".join(str(s) for s in shape)
        raise TaughtPointFileError(
            path, f"{key!r} must have shape {want}, got {list(a.shape) or 'a scalar'}"
        )
    if not np.all(np.isfinite(a)):
        raise TaughtPointFileError(path, f"{key!r} contains NaN or infinity")
    return a


def load_taught_point(path: str | Path) -> TaughtPoint:
    """Read a taught-point file (docs/mouth.md). Raises TaughtPointFileError naming the
    file and the defect (missing, not JSON, wrong schema, wrong units/frame, wrong shape,
    bad covariance)."""
    p = Path(path)
    doc = read_json_object(p, TaughtPointFileError, hint="teach one with 'stereodist teach mouth'")
    check_header(doc, p, TaughtPointFileError, schema=SCHEMA, reads="this stereodist reads")
    for key in ("point_mm", "cov_mm2"):
        if key not in doc:
            raise TaughtPointFileError(p, f"missing {key!r}")
    xyz = numbers(doc["point_mm"], (3,), p, "point_mm")
    cov = numbers(doc["cov_mm2"], (3, 3), p, "cov_mm2")
    try:
        check_covariance(cov, "'cov_mm2'")
    except InputError as exc:
        raise TaughtPointFileError(p, str(exc)) from exc
    name = doc.get("name", "mouth")
    if not isinstance(name, str) or not name or "," in name:
        raise TaughtPointFileError(p, f"'name' must be a non-empty string without commas: {name!r}")
    taught = doc.get("taught") or {}
    rig = doc.get("rig")
    if not isinstance(taught, dict) or not (rig is None or isinstance(rig, dict)):
        raise TaughtPointFileError(p, "'taught' and 'rig' must be JSON objects (or null)")
    lips = doc.get("lips_record")
    return TaughtPoint(
        xyz, cov, name=name, taught=taught, rig=rig,
        lips=None if lips is None else read_lips_record(lips, p),
    )  # fmt: skip


def read_lips_record(doc: Any, path: Path) -> LipsRecord:
    """The ``lips_record`` object of a taught-point file (docs/mouth.md); raises
    TaughtPointFileError naming the file and the defect."""
    if not isinstance(doc, dict):
        raise TaughtPointFileError(path, "'lips_record' must be a JSON object (or null)")
    for key in ("offset_mm", "cov_mm2", "pairs_used"):
        if key not in doc:
            raise TaughtPointFileError(path, f"'lips_record' is missing {key!r}")
    off = numbers(doc["offset_mm"], (3,), path, "lips_record.offset_mm")
    cov = numbers(doc["cov_mm2"], (3, 3), path, "lips_record.cov_mm2")
    try:
        check_covariance(cov, "'lips_record.cov_mm2'")
    except InputError as exc:
        raise TaughtPointFileError(path, str(exc)) from exc
    n = doc["pairs_used"]
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise TaughtPointFileError(path, f"'lips_record.pairs_used' must be >= 1, got {n!r}")
    known = {"method", "offset_mm", "cov_mm2", "pairs_used", "pairs_rejected"}
    known |= {"spread_mm", "drift_mm", "sd_mm"}
    try:
        sd = numbers(doc.get("sd_mm", [0.0, 0.0, 0.0]), (3,), path, "lips_record.sd_mm")
        return LipsRecord(
            off,
            0.5 * (cov + cov.T),
            pairs_used=n,
            pairs_rejected=int(doc.get("pairs_rejected", 0)),
            spread_mm=float(doc.get("spread_mm", 0.0)),
            drift_mm=float(doc.get("drift_mm", 0.0)),
            sd_mm=(float(sd[0]), float(sd[1]), float(sd[2])),
            info={k: v for k, v in doc.items() if k not in known},
        )
    except (TypeError, ValueError) as exc:
        raise TaughtPointFileError(path, f"'lips_record': {exc}") from exc


def write_taught_point(point: TaughtPoint, path: str | Path) -> Path:
    """Write ``point`` as a taught-point file (atomically: a temporary file renamed)."""
    from stereodist import fileio

    p = Path(path)
    fileio.write_text(p, json.dumps(point.to_json(), indent=2) + "\n")
    return p


def _parse_arg(arg: str) -> tuple[list[str], dict[str, str]]:
    """``"a,b,c,k=v"`` -> (['a', 'b', 'c'], {'k': 'v'})."""
    pos: list[str] = []
    opts: dict[str, str] = {}
    for part in (s.strip() for s in arg.split(",")):
        if "=" in part:
            k, v = part.split("=", 1)
            opts[k.strip()] = v.strip()
        elif part:
            pos.append(part)
    return pos, opts


@register(
    "fixed",
    syntax="fixed:X,Y,Z | fixed:FILE.json[,check=face]",
    help="a taught fixed point (mm, frame L), typed or from 'stereodist teach mouth'",
)
class FixedTarget:
    """Image-free target: a fixed point of frame L with its covariance.

    ARGUMENTS
        point: the taught point. check: a face-mouth target (or None) whose reading
            cross-checks the point every pair (see the module docstring).
        check_k: the disagreement threshold in combined σ.
        origin: ``"typed"`` or the file path (goes into ``extra``).
    """

    kind: ClassVar[str] = "fixed"

    def __init__(
        self,
        point: TaughtPoint,
        *,
        check: Target | None = None,
        check_k: float = CHECK_K,
        check_timeout_s: float = CHECK_TIMEOUT_S,
        origin: str = "typed",
    ) -> None:
        self.point = point
        self.names = (point.name,)
        self.check = check
        self.check_k = float(check_k)
        self.check_timeout_s = float(check_timeout_s)
        self.origin = origin
        self.last_check: Observation | None = None
        self.check_record = CheckRecord()
        self._t_s: float | None = None

    def observe_time(self, t_s: float) -> None:
        """The pipeline's clock for the next pair (the source's capture time, s): the
        face check's unavailability is timed on it (default: ``time.monotonic()``)."""
        self._t_s = float(t_s)

    @property
    def image_needs(self) -> ImageNeeds:
        """``"grey"``: the point itself looks at no image; with a ``check`` target,
        what that one needs (a check that does not say needs colour)."""
        if self.check is None:
            return "grey"
        needs: ImageNeeds = getattr(self.check, "image_needs", "colour")
        return needs

    @classmethod
    def from_spec(cls, arg: str | None, **options: Any) -> FixedTarget:
        """Build from the text after ``fixed:`` (see the module docstring). ``options``
        may carry ``calib`` (the rig file in use: a file taught with another calibration
        is refused) and face-mouth's own options (``models_dir``)."""
        if not arg:
            raise InputError("--targets fixed: needs X,Y,Z (mm, frame L) or a FILE.json")
        pos, opts = _parse_arg(arg)
        unknown = set(opts) - {"name", "sigma", "check", "check_timeout"}
        if unknown:
            raise InputError(
                f"--targets fixed:{arg}: unknown option(s) {', '.join(sorted(unknown))}"
                " (known: name=, sigma=, check=face, check_timeout=S)"
            )
        timeout = CHECK_TIMEOUT_S
        if "check_timeout" in opts:
            try:
                timeout = float(opts["check_timeout"])
            except ValueError:
                timeout = math.nan
            if not (timeout > 0 and math.isfinite(timeout)):
                raise InputError(
                    f"--targets fixed:{arg}: check_timeout must be a number of seconds > 0"
                )
        if len(pos) == 3:
            try:
                xyz = [float(v) for v in pos]
            except ValueError:
                xyz = None
        else:
            xyz = None
        if xyz is not None:
            if not all(math.isfinite(v) for v in xyz):
                raise InputError(f"--targets fixed:{arg}: coordinates must be finite")
            try:
                s = float(opts.get("sigma", 0.0))
            except ValueError as exc:
                raise InputError(f"--targets fixed:{arg}: sigma must be a number (mm)") from exc
            if not (s >= 0 and math.isfinite(s)):
                raise InputError(f"--targets fixed:{arg}: sigma must be >= 0 (mm)")
            name = opts.get("name") or "fixed:" + ",".join(pos)
            point = TaughtPoint(np.array(xyz), np.eye(3) * s * s, name=name)
            origin = "typed"
        elif len(pos) == 1:
            if "sigma" in opts:
                raise InputError(
                    f"--targets fixed:{arg}: sigma= is for typed points; a file has its own σ"
                )
            point = load_taught_point(pos[0])
            if opts.get("name"):
                point = TaughtPoint(
                    point.xyz_mm,
                    point.cov_mm,
                    name=opts["name"],
                    taught=point.taught,
                    rig=point.rig,
                    lips=point.lips,
                )
            calib = options.get("calib")
            taught_sha = (point.rig or {}).get("sha256")
            if calib and taught_sha and Path(calib).is_file() and file_sha256(calib) != taught_sha:
                raise InputError(
                    f"--targets fixed:{pos[0]}: taught with another calibration "
                    f"({(point.rig or {}).get('file')}); teach the mouth again with {calib}"
                )
            origin = pos[0]
        else:
            raise InputError(
                f"--targets fixed:{arg}: expected X,Y,Z (three numbers, mm) or one FILE.json"
            )
        check = None
        if "check" in opts:
            if opts["check"] != "face":
                raise InputError(f"--targets fixed:{arg}: check={opts['check']} (known: face)")
            from stereodist.targets.face_mouth import FaceMouthTarget

            check = FaceMouthTarget.from_spec(None, **options)
        return cls(point, check=check, check_timeout_s=timeout, origin=origin)

    def reset(self) -> None:
        if self.check is not None:
            self.check.reset()

    @property
    def check_summary(self) -> dict[str, Any] | None:
        """The face check's record over the run (None without ``check=face``):
        ``{"pairs", "available", "agree", "disagree", "available_share"}``."""
        return None if self.check is None else self.check_record.summary()

    def locate(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8], stereo: SparseStereo
    ) -> list[Observation]:
        """One image-free observation (the point and its covariance); with a face
        cross-check, also the check's verdict in ``extra`` and, on disagreement, a
        ``mouth:`` flag."""
        p = self.point
        o = Observation(
            p.name,
            kind=self.kind,
            xyz_mm=p.xyz_mm.copy(),
            cov_mm=p.cov_mm.copy(),
            image_free=True,
            extra={"origin": self.origin},
        )
        if self.check is not None:
            import time

            t = self._t_s if self._t_s is not None else time.monotonic()
            self._t_s = None
            face = self.check.locate(left, right, stereo)[0]
            self.last_check = face
            verdict = cross_check(
                p.xyz_mm, p.cov_mm, face, k=self.check_k, name=p.name, record=p.lips
            )
            rec = self.check_record
            rec.add(verdict.summary["state"], t)
            o.extra["check"] = {**verdict.summary, **rec.running(t)}
            o.message.update(face.message)  # the mouth's state fields
            if verdict.flag is not None:
                o.flag(DEGRADED, verdict.flag)
            gone = rec.unavailable_s(t)
            if gone >= self.check_timeout_s:
                o.flag(
                    DEGRADED,
                    f"mouth:{p.name}: face check unavailable for {gone:.0f} s"
                    f" ({verdict.summary.get('why', '')})",
                )
        return [o]


@dataclass
class CheckRecord:
    """The face check over a run: pairs, how many could speak, and since when it has
    not (source clock, s)."""

    pairs: int = 0
    agree: int = 0
    disagree: int = 0
    unavailable_since: float | None = None

    def add(self, state: str, t_s: float) -> None:
        self.pairs += 1
        if state == "agree":
            self.agree += 1
        elif state == "disagree":
            self.disagree += 1
        if state == "unavailable":
            if self.unavailable_since is None:
                self.unavailable_since = t_s
        else:
            self.unavailable_since = None

    def unavailable_s(self, t_s: float) -> float:
        """How long the check has not been able to speak (0 when it could this pair)."""
        return 0.0 if self.unavailable_since is None else max(t_s - self.unavailable_since, 0.0)

    def running(self, t_s: float) -> dict[str, Any]:
        return {
            "available_share": round((self.agree + self.disagree) / max(self.pairs, 1), 3),
            "pairs": self.pairs,
            "unavailable_s": round(self.unavailable_s(t_s), 2),
        }

    def summary(self) -> dict[str, Any]:
        avail = self.agree + self.disagree
        return {
            "pairs": self.pairs,
            "available": avail,
            "agree": self.agree,
            "disagree": self.disagree,
            "available_share": round(avail / max(self.pairs, 1), 3),
        }


@dataclass(frozen=True)
class CheckVerdict:
    """The face cross-check of one pair: ``summary`` (JSON-ready), ``flag`` (a
    ``mouth:`` reason, or None)."""

    summary: dict[str, Any]
    flag: str | None


def cross_check(
    taught_xyz: ArrayLike,
    taught_cov: ArrayLike,
    face: Observation,
    *,
    k: float = CHECK_K,
    k_3d: float = CHECK_K_3D,
    name: str = "mouth",
    record: LipsRecord | None = None,
) -> CheckVerdict:
    """Compare a taught point with a face-mouth observation.

    With a lips ``record`` (the taught file's ``lips_record``: where face-mouth put the
    lips against the taught point at teaching time) the live lips point is compared in
    3D with ``taught + offset`` (:func:`~stereodist.targets.lips_record.record_check`:
    ``C`` the live reading's covariance plus the record's), flagged beyond ``k σ_d``
    along the difference or a Mahalanobis distance beyond ``k_3d``; the summary's
    ``"test"`` is ``"lips record"``. Without one (``"test"``: ``"along the normal"``),
    as follows.

    The check speaks only when the face mouth is found (``xyz_mm`` set) and carries no
    flag of its own (an occluded or untrusted landmark mouth proves nothing). The
    disagreement is the distance |a - b| against the σ of that distance along the
    difference, ``σ_d = sqrt(uᵀ C u)``; it is flagged beyond ``k σ_d``, or when its
    Mahalanobis distance ``sqrt(dᵀ C⁻¹ d)`` exceeds ``k_3d`` (the covariance is thin
    across the face, long along it: :data:`CHECK_K_3D`), ``C = C_a + C_b`` plus, when
    the face gives its lips' tangent plane (``extra["lip_normal"]``,
    ``extra["lip_depth_sigma_mm"]``, face-mouth's :func:`~stereodist.targets.face_mouth.lip_plane`),
    :data:`CHECK_RELIEF_MM`² along its normal (a taught disc's card in front of the
    lips). With that plane it is also flagged when the taught point is off the lips
    along its own line of sight by more than ``k`` of that offset's σ
    (:func:`line_of_sight_offset`): a slip along the line of sight at a steep view,
    inside the ellipsoid (long along the receding face), off the lips' stereo depth.

    name: the taught point's name (in the reason ``mouth:<name>: ...``).

    RETURNED VALUE
        CheckVerdict with summary ``{"state": "agree"|"disagree"|"unavailable",
        "distance_mm", "sigma_mm", "mahalanobis", "why"}``, with the plane also
        ``"los_offset_mm"`` (+: the taught point behind the lips) and ``"los_sigma_mm"``.
    """
    if face.xyz_mm is None or face.cov_mm is None:
        return CheckVerdict({"state": "unavailable", "why": face.note or "no face"}, None)
    if face.flags:
        return CheckVerdict({"state": "unavailable", "why": face.flags[0][1]}, None)
    if record is not None:
        r = record_check(taught_xyz, record, face.xyz_mm, face.cov_mm)
        d, s, m = r["distance_mm"], r["sigma_mm"], r["mahalanobis"]
        summary = {
            "test": "lips record",
            "distance_mm": round(d, 3),
            "sigma_mm": round(s, 3),
            "mahalanobis": round(m, 2),
        }
        if d > k * s or m > k_3d:
            why = (
                f"more than {k:g} x its σ {s:.1f} mm"
                if d > k * s
                else f"Mahalanobis {m:.1f} > {k_3d:g}; σ along it {s:.1f} mm"
            )
            return CheckVerdict(
                {"state": "disagree", **summary},
                f"mouth:{name}: the face landmarks put the lips {d:.1f} mm from where they"
                f" were when the mouth was taught ({why}): helmet slipped or head moved",
            )
        return CheckVerdict({"state": "agree", **summary}, None)
    a = np.asarray(taught_xyz, np.float64)
    diff = np.asarray(face.xyz_mm, np.float64) - a
    C = np.asarray(taught_cov, np.float64) + np.asarray(face.cov_mm, np.float64)
    normal = face.extra.get("lip_normal")
    s_dep = face.extra.get("lip_depth_sigma_mm")
    if normal is not None:
        # a correct taught point stands off the lips by up to a card's thickness
        n = np.asarray(normal, np.float64)
        C = C + CHECK_RELIEF_MM**2 * np.outer(n, n)
    d, s, m = separation(diff, C)
    summary = {
        "test": "along the normal",
        "distance_mm": round(d, 3),
        "sigma_mm": round(s, 3),
        "mahalanobis": round(m, 2),
    }
    los = None
    if normal is not None and s_dep is not None:
        los = line_of_sight_offset(
            a, np.asarray(taught_cov, np.float64), np.asarray(face.xyz_mm, np.float64),
            np.asarray(normal, np.float64), float(s_dep),
        )  # fmt: skip
    if los is not None:
        summary.update({"los_offset_mm": round(los[0], 2), "los_sigma_mm": round(los[1], 2)})
    if d > k * s or m > k_3d:
        why = (
            f"more than {k:g} x its σ {s:.1f} mm"
            if d > k * s
            else f"outside the ± ellipsoid: Mahalanobis {m:.1f} > {k_3d:g}; σ along it {s:.1f} mm"
        )
        return CheckVerdict(
            {"state": "disagree", **summary},
            f"mouth:{name}: the face landmarks put the mouth {d:.1f} mm from the taught point"
            f" ({why}): helmet slipped or head moved",
        )
    if los is not None and abs(los[0]) > k * los[1]:
        side = "behind" if los[0] > 0 else "in front of"
        return CheckVerdict(
            {"state": "disagree", **summary},
            f"mouth:{name}: the taught point is {abs(los[0]):.1f} mm {side} the lips along its"
            f" line of sight (more than {k:g} x its σ {los[1]:.1f} mm): helmet slipped or head"
            " moved",
        )
    return CheckVerdict({"state": "agree", **summary}, None)


def line_of_sight_offset(
    taught_xyz: NDArray[np.float64],
    taught_cov: NDArray[np.float64],
    lip_xyz: NDArray[np.float64],
    normal: NDArray[np.float64],
    depth_sigma_mm: float,
) -> tuple[float, float] | None:
    """How far a taught point is behind (+) or in front of (-) the lips' tangent plane
    along its own line of sight from the left camera, and the σ of that offset.

    SYNOPSIS
        >>> lips, n = np.array([0.0, 0.0, 100.0]), np.array([0.0, 0.0, -1.0])
        >>> r, s = line_of_sight_offset(np.array([0.0, 0.0, 110.0]), np.zeros((3, 3)), lips, n, 0.5)
        >>> round(r, 3), round(s, 3)  # behind the lips: the depth σ alone here
        (10.0, 0.5)
        >>> r, s = line_of_sight_offset(np.array([0.0, 0.0, 90.0]), np.zeros((3, 3)), lips, n, 0.5)
        >>> round(r, 3), round(s, 3)  # in front: and a card's relief
        (-10.0, 1.118)

    ARGUMENTS
        taught_xyz: (3,) the taught point, frame L (mm); taught_cov: its (3, 3)
        covariance (mm²). lip_xyz: (3,) the lips' mouth centre (its depth matched in
        the images), normal: (3,) the face's unit normal there (the plane through
        ``lip_xyz``). depth_sigma_mm: the σ of the plane's depth along the line of sight.

    RETURNED VALUE
        ``(offset_mm, sigma_mm)``: the offset ``|T| - |S|`` (``S`` where the ray of ``T``
        meets the plane) and its σ on that side: the plane's depth σ and, along the
        normal (divided by the cosine of the ray against it), the taught point's σ, the
        plane's tilt error :data:`CHECK_NORMAL_SIGMA_RAD` times the lever
        ``|S - lip_xyz|`` and, in front of the lips only (offset < 0),
        :data:`CHECK_RELIEF_MM` (a taught disc's card: in front, never behind). None
        when the ray meets the plane more steeply than :data:`CHECK_MAX_GRAZING_DEG` or
        behind the camera.
    """
    rng = float(np.linalg.norm(taught_xyz))
    if not rng > 0:
        return None
    u = taught_xyz / rng
    cos_n = abs(float(normal @ u))
    if cos_n < math.cos(math.radians(CHECK_MAX_GRAZING_DEG)):
        return None
    s_hit = float(normal @ lip_xyz) / float(normal @ u)
    if not s_hit > 0:
        return None
    lever = float(np.linalg.norm(s_hit * u - lip_xyz))
    offset = rng - s_hit
    relief = CHECK_RELIEF_MM if offset < 0 else 0.0
    # the taught point's own error moves the offset along the normal too: across the
    # ray it moves the ray, whose hit on the plane slides by tan(angle) of it (the
    # offset is n·(T - lips) / cos: its gradient in T is n / cos)
    off_normal = math.hypot(relief, CHECK_NORMAL_SIGMA_RAD * lever) / cos_n
    var = depth_sigma_mm**2 + float(normal @ taught_cov @ normal) / cos_n**2 + off_normal**2
    return offset, math.sqrt(var)
