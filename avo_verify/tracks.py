"""Recorded obstacle tracks: reading, validating and transforming logged motion.

A track is one obstacle whose motion is a sequence of timed samples ``(t, x, y)`` (s, m): it
exists from its first sample to its last, and between samples it moves linearly (its velocity
is piecewise constant). Their motion and exact separation in the simulator live in
:mod:`avo_verify.track_motion`; this module reads the files and the ``[[tracks]]`` tables of a
scenario (``docs/scenario-tracks.md``).

File formats
------------
``csv``
    A header naming at least the columns ``t``, ``id``, ``x``, ``y`` (s, integer, m, m) and
    optionally ``radius`` (m); other columns are ignored. Rows of one id need not be adjacent.
``eth-ucy``
    The pedestrian-dataset text format: whitespace-separated ``frame id x y`` per line, no
    header; ``t = frame * frame_dt``.

Every problem raises :class:`TrackError` naming the file, the line and the reason: missing
columns, a non-numeric or non-finite (NaN, inf) value, a non-integral id, a time that does not
increase within an id, a duplicate ``(t, id)``, an id with a changing radius, an obstacle that
overlaps the rover at the scenario's first sample.

Transform of a track (all per track, applied in this order)
----------------------------------------------------------
``rotation_deg`` turns the recorded path rigidly about its first sample, ``offset`` (m) is
added to every position, and the scenario time ``t`` maps to the track time
``time_offset + time_scale * t`` (``time_scale`` > 0: larger is faster). Campaign
perturbations use exactly these three (:func:`perturb_track`).

The readers are hand-written on :mod:`csv` and :meth:`str.split` (not pandas) because every
error has to name its line, which pandas' parsers do not report for values they coerce.
"""

from __future__ import annotations

import csv
import decimal
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError

__all__ = [
    "FORMATS",
    "Track",
    "TrackError",
    "parse_track_tables",
    "perturb_track",
    "perturb_tracks",
    "read_track_file",
    "track_to_table",
]

FORMATS: tuple[str, ...] = ("csv", "eth-ucy")
"""Track file formats :func:`read_track_file` reads."""

_FILE_KEYS = (
    "file",
    "format",
    "frame_dt",
    "radius",
    "ids",
    "offset",
    "time_offset",
    "rotation_deg",
    "time_scale",
)
_INLINE_KEYS = ("id", "radius", "samples", "offset", "time_offset", "rotation_deg", "time_scale")


class TrackError(InputError):
    """A track that cannot be used: names the source (file), the key or line, and the reason."""


@dataclass(frozen=True)
class Track:
    """One recorded obstacle.

    Attributes
    ----------
    id : int
        The id in the recording.
    t : tuple of float
        Sample times on the track's clock (s), strictly increasing.
    xy : tuple of (float, float)
        Recorded positions (m).
    radius : float
        Obstacle radius (m).
    offset : (float, float)
        Added to every position after the rotation (m).
    time_offset : float
        Track time at which the scenario's ``t = 0`` falls (s).
    rotation_deg : float
        Rigid rotation of the path about its first sample (deg).
    time_scale : float
        Track seconds per scenario second (> 0).
    source, lines
        Where the samples came from (provenance for error messages; not compared).
    """

    id: int
    t: tuple[float, ...]
    xy: tuple[tuple[float, float], ...]
    radius: float
    offset: tuple[float, float] = (0.0, 0.0)
    time_offset: float = 0.0
    rotation_deg: float = 0.0
    time_scale: float = 1.0
    source: str = field(default="", compare=False)
    lines: tuple[int, ...] = field(default=(), compare=False)

    def affine(self) -> tuple[float, float, float, float]:
        """``(cos, sin, bx, by)``: scenario position ``= R(rotation) p + (bx, by)`` (m)."""
        h = math.radians(self.rotation_deg)
        c, s = (1.0, 0.0) if self.rotation_deg == 0.0 else (math.cos(h), math.sin(h))
        px, py = self.xy[0]
        bx = px + self.offset[0] - (c * px - s * py)
        by = py + self.offset[1] - (s * px + c * py)
        return c, s, bx, by

    def scenario_times(self) -> np.ndarray:
        """Sample times on the scenario's clock (s)."""
        return (np.asarray(self.t) - self.time_offset) / self.time_scale

    def scenario_xy(self) -> np.ndarray:
        """Sample positions in the scenario frame ``(n, 2)`` (m)."""
        c, s, bx, by = self.affine()
        p = np.asarray(self.xy, dtype=float).reshape(-1, 2)
        return np.column_stack((c * p[:, 0] - s * p[:, 1] + bx, s * p[:, 0] + c * p[:, 1] + by))

    def position_at(self, u: float) -> tuple[float, float] | None:
        """Scenario-frame position at scenario time ``u`` (s); None when absent."""
        tau = self.scenario_times()
        if not (tau[0] <= u <= tau[-1]):
            return None
        p = self.scenario_xy()
        return (float(np.interp(u, tau, p[:, 0])), float(np.interp(u, tau, p[:, 1])))

    def mean_speed(self) -> float:
        """Recorded path length over recorded duration (m/s, track clock); 0 for one sample."""
        if len(self.t) < 2:
            return 0.0
        p = np.asarray(self.xy)
        return float(np.hypot(*np.diff(p, axis=0).T).sum() / (self.t[-1] - self.t[0]))

    def max_speed(self) -> float:
        """Fastest piece between two samples (m/s, scenario clock); 0 for one sample."""
        if len(self.t) < 2:
            return 0.0
        step = np.hypot(*np.diff(np.asarray(self.xy), axis=0).T)
        return float((step / np.diff(self.scenario_times())).max())


def perturb_track(
    track: Track, shift: tuple[float, float], rotation_deg: float, speed_delta: float
):
    """A rigidly shifted, rotated and time-scaled copy (a campaign perturbation).

    Parameters
    ----------
    shift : (float, float)
        Added to ``offset`` (m).
    rotation_deg : float
        Added to ``rotation_deg`` (deg): the path turns about its first sample.
    speed_delta : float
        Change of the mean speed (m/s): ``time_scale`` is multiplied by
        ``1 + speed_delta / mean_speed`` (unchanged for a track that does not move).

    Returns
    -------
    Track or None
        None when the new time scale would not be positive (rejected, as a negative speed).
    """
    v = track.mean_speed()
    factor = 1.0 + speed_delta / v if v > 0.0 else 1.0
    if not factor > 0.0:
        return None
    return replace(
        track,
        offset=(track.offset[0] + shift[0], track.offset[1] + shift[1]),
        rotation_deg=track.rotation_deg + rotation_deg,
        time_scale=track.time_scale * factor,
    )


def perturb_tracks(
    tracks: Sequence[Track],
    draws: np.ndarray,
    position_sigma: float,
    heading_sigma_deg: float,
    speed_sigma: float,
    rover_xy: tuple[float, float],
    rover_radius: float,
) -> tuple[Track, ...] | None:
    """A campaign's perturbation of the recorded tracks (four standard normals per track).

    The constant-velocity sigmas act on a track as a whole: ``position_sigma`` (m) shifts it
    rigidly (``offset``), ``heading_sigma_deg`` rotates it rigidly about its first sample, and
    ``speed_sigma`` (m/s) scales its time so that its mean speed changes by that much
    (:func:`perturb_track`). None when a draw is rejected (a non-positive time scale, or an
    overlap with the rover at ``t = 0``), for the caller's rejection sampling.
    """
    out = []
    for j, tr in enumerate(tracks):
        q = draws[4 * j : 4 * j + 4]
        t2 = perturb_track(
            tr,
            (position_sigma * q[0], position_sigma * q[1]),
            heading_sigma_deg * q[2],
            speed_sigma * q[3],
        )
        if t2 is None:
            return None
        try:
            check_start_overlap(t2, rover_xy, rover_radius)
        except TrackError:
            return None
        out.append(t2)
    return tuple(out)


# --------------------------------------------------------------------------- files


def _num(text: str, source: str, line: int, column: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise TrackError(
            source, f"line {line}", f"{column}: not a number: {_excerpt(text)}"
        ) from None
    if not math.isfinite(v):
        raise TrackError(source, f"line {line}", f"{column}: must be finite, got {_excerpt(text)}")
    return v


_ID_MAX = 2**63 - 1
"""Ids are exact integers of TOML's range (signed 64 bits): a scenario's ``ids`` array
reads them back unchanged."""


def _int_id(text: str, source: str, line: int) -> int:
    """The id written as ``text``, exactly: an integer literal (``42``, ``-7``) or a decimal
    one with an integral value (``1.0000000e+00``, as ETH/UCY files write them), read with
    :class:`decimal.Decimal` so that 9007199254740993 stays itself (a float would make it
    ...992). Ids outside TOML's signed 64-bit range are refused, never rounded."""
    bad = TrackError(source, f"line {line}", f"id: must be an integer, got {_excerpt(text)}")
    if len(text) > 40:  # a 64-bit integer has at most 20 digits; 1.0e+00 forms stay short
        raise bad
    try:
        d = decimal.Decimal(text)
    except decimal.InvalidOperation:
        raise bad from None
    if not d.is_finite() or (d.adjusted() <= 19 and d != d.to_integral_value()):
        raise bad
    if d.adjusted() > 19 or not -_ID_MAX - 1 <= int(d) <= _ID_MAX:  # int() of 1e400: no
        raise TrackError(
            source, f"line {line}", f"id: outside the signed 64-bit range, got {_excerpt(text)}"
        )
    return int(d)


def _excerpt(text: str, n: int = 40) -> str:
    """``repr`` of at most ``n`` characters of ``text`` (a value echoed in an error: short and
    with control characters escaped)."""
    return repr(text if len(text) <= n else text[:n] + "...")


def _rows_csv(text: str, source: str) -> list[tuple[int, float, int, float, float, float | None]]:
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if header is None:
        raise TrackError(source, "line 1", "empty file (expected a header t,id,x,y)")
    names = [h.strip() for h in header]
    missing = [c for c in ("t", "id", "x", "y") if c not in names]
    if missing:
        raise TrackError(
            source,
            "line 1",
            f"missing columns {', '.join(missing)} (the first line is {_excerpt(','.join(names))})",
        )
    col = {c: names.index(c) for c in ("t", "id", "x", "y")}
    r_col = names.index("radius") if "radius" in names else None
    rows = []
    for fields in reader:
        line = reader.line_num
        if not fields or all(not f.strip() for f in fields):
            continue
        if len(fields) != len(names):
            raise TrackError(
                source, f"line {line}", f"{len(fields)} values, the header has {len(names)}"
            )
        radius = None
        if r_col is not None:
            radius = _num(fields[r_col].strip(), source, line, "radius")
            if radius < 0.0:
                raise TrackError(source, f"line {line}", f"radius: must be >= 0 m, got {radius}")
        rows.append(
            (
                line,
                _num(fields[col["t"]].strip(), source, line, "t"),
                _int_id(fields[col["id"]].strip(), source, line),
                _num(fields[col["x"]].strip(), source, line, "x"),
                _num(fields[col["y"]].strip(), source, line, "y"),
                radius,
            )
        )
    return rows


def _rows_eth_ucy(text: str, source: str, frame_dt: float) -> list[tuple]:
    rows = []
    for line, raw in enumerate(text.splitlines(), start=1):
        parts = raw.split()
        if not parts:
            continue
        if len(parts) != 4:
            raise TrackError(
                source, f"line {line}", f"expected 4 values (frame id x y), got {len(parts)}"
            )
        frame = _num(parts[0], source, line, "frame")
        rows.append(
            (
                line,
                frame * frame_dt,
                _int_id(parts[1], source, line),
                _num(parts[2], source, line, "x"),
                _num(parts[3], source, line, "y"),
                None,
            )
        )
    return rows


def read_track_file(
    path: str | Path,
    fmt: str,
    *,
    frame_dt: float | None = None,
    radius: float | None = None,
    ids: Sequence[int] | None = None,
) -> tuple[Track, ...]:
    """Read a track file into one :class:`Track` per id (sorted by id; untransformed).

    Parameters
    ----------
    path : str or Path
    fmt : {"csv", "eth-ucy"}
    frame_dt : float, optional
        Seconds per frame number (``eth-ucy`` only; required there).
    radius : float, optional
        Obstacle radius (m) for every id; required unless the file has a ``radius`` column
        (the column wins where both are given).
    ids : sequence of int, optional
        Keep only these ids (each must occur in the file).

    Raises
    ------
    TrackError
        Naming the file, the line and the reason.
    """
    source = str(path)
    if fmt not in FORMATS:
        raise TrackError(
            source, "format", f"unknown format {fmt!r} (allowed: {', '.join(FORMATS)})"
        )
    try:
        text = Path(path).read_bytes().decode("utf-8-sig")  # a spreadsheet's BOM is no column
    except OSError as exc:
        raise TrackError(source, "", f"cannot read file ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise TrackError(source, "", f"not UTF-8 text ({exc.reason})") from None
    if fmt == "csv":
        rows = _rows_csv(text, source)
    else:
        if frame_dt is None or not (frame_dt > 0.0 and math.isfinite(frame_dt)):
            raise TrackError(source, "frame_dt", f"eth-ucy needs frame_dt > 0 s, got {frame_dt!r}")
        rows = _rows_eth_ucy(text, source, frame_dt)
    by_id: dict[int, list[tuple]] = {}
    seen: dict[tuple[float, int], int] = {}
    for row in rows:
        line, t, i = row[0], row[1], row[2]
        if (t, i) in seen:
            raise TrackError(
                source,
                f"line {line}",
                f"duplicate (t, id) = ({t!r}, {i}) (first on line {seen[t, i]})",
            )
        seen[t, i] = line
        prev = by_id.setdefault(i, [])
        if prev and t <= prev[-1][1]:
            raise TrackError(
                source,
                f"line {line}",
                f"time {t!r} s of id {i} does not increase "
                f"(line {prev[-1][0]} has {prev[-1][1]!r})",
            )
        if prev and row[5] != prev[0][5]:
            raise TrackError(
                source, f"line {line}", f"radius of id {i} changes ({prev[0][5]!r} to {row[5]!r})"
            )
        prev.append(row)
    if not by_id:
        raise TrackError(source, "", "no samples")
    wanted = sorted(by_id) if ids is None else list(ids)
    for i in wanted:
        if i not in by_id:
            raise TrackError(source, "ids", f"id {i} is not in the file (ids: {sorted(by_id)})")
    out = []
    for i in wanted:
        rs = by_id[i]
        r = rs[0][5] if rs[0][5] is not None else radius
        if r is None:
            raise TrackError(source, "radius", "needed: the file has no radius column")
        out.append(
            Track(
                id=i,
                t=tuple(x[1] for x in rs),
                xy=tuple((x[3], x[4]) for x in rs),
                radius=float(r),
                source=source,
                lines=tuple(x[0] for x in rs),
            )
        )
    return tuple(out)


# --------------------------------------------------------------------------- scenario tables


def _number(v: Any, source: str, key: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise TrackError(source, key, f"expected a finite number, got {v!r}")
    return float(v)


def _point(v: Any, source: str, key: str) -> tuple[float, float]:
    if not isinstance(v, list | tuple) or len(v) != 2:
        raise TrackError(source, key, f"expected [x, y] (two numbers, m), got {v!r}")
    return (_number(v[0], source, f"{key}[0]"), _number(v[1], source, f"{key}[1]"))


def _base_dir(source: str) -> Path:
    if source.startswith("builtin:"):
        return Path(str(resources.files("avo_verify") / "data" / "scenarios"))
    if source.startswith("<"):
        return Path.cwd()
    return Path(source).parent


def _inline(raw: Mapping[str, Any], source: str, key: str) -> Track:
    samples = raw.get("samples")
    if not isinstance(samples, list) or not samples:
        raise TrackError(source, f"{key}.samples", "expected a non-empty array of [t, x, y]")
    t: list[float] = []
    xy: list[tuple[float, float]] = []
    for n, row in enumerate(samples):
        k = f"{key}.samples[{n}]"
        if not isinstance(row, list) or len(row) != 3:
            raise TrackError(source, k, f"expected [t, x, y] (s, m, m), got {row!r}")
        tn = _number(row[0], source, f"{k}[0]")
        if t and tn <= t[-1]:
            raise TrackError(source, k, f"time {tn!r} s does not increase (previous {t[-1]!r})")
        t.append(tn)
        xy.append((_number(row[1], source, f"{k}[1]"), _number(row[2], source, f"{k}[2]")))
    i = raw.get("id", 0)
    if isinstance(i, bool) or not isinstance(i, int):
        raise TrackError(source, f"{key}.id", f"expected an integer, got {i!r}")
    if "radius" not in raw:
        raise TrackError(source, f"{key}.radius", "missing required key")
    return Track(
        id=i,
        t=tuple(t),
        xy=tuple(xy),
        radius=_number(raw["radius"], source, f"{key}.radius"),
        source=source,
    )


def _from_file(raw: Mapping[str, Any], source: str, key: str) -> tuple[Track, ...]:
    f = raw["file"]
    if not isinstance(f, str) or not f:
        raise TrackError(source, f"{key}.file", f"expected a file name, got {f!r}")
    fmt = raw.get("format", "csv")
    if fmt not in FORMATS:
        raise TrackError(
            source, f"{key}.format", f"expected one of {', '.join(FORMATS)}, got {fmt!r}"
        )
    frame_dt = None
    if "frame_dt" in raw:
        if fmt != "eth-ucy":
            raise TrackError(source, f"{key}.frame_dt", 'only for format = "eth-ucy"')
        frame_dt = _number(raw["frame_dt"], source, f"{key}.frame_dt")
        if frame_dt <= 0.0:
            raise TrackError(source, f"{key}.frame_dt", f"must be > 0 s, got {frame_dt!r}")
    elif fmt == "eth-ucy":
        raise TrackError(source, f"{key}.frame_dt", "missing (seconds per frame, eth-ucy)")
    radius = _number(raw["radius"], source, f"{key}.radius") if "radius" in raw else None
    ids = raw.get("ids")
    if ids is not None and (
        not isinstance(ids, list)
        or not all(isinstance(i, int) and not isinstance(i, bool) for i in ids)
    ):
        raise TrackError(source, f"{key}.ids", f"expected an array of integers, got {ids!r}")
    path = Path(f) if Path(f).is_absolute() else _base_dir(source) / f
    return read_track_file(path, fmt, frame_dt=frame_dt, radius=radius, ids=ids)


def parse_track_tables(
    raw: Any,
    source: str,
    rover_xy: tuple[float, float],
    rover_radius: float,
) -> tuple[Track, ...]:
    """Validate the ``[[tracks]]`` tables of a scenario into tracks (one per recorded id).

    A table either names a ``file`` (with ``format``, ``frame_dt``, ``radius``, ``ids``) or
    holds its ``samples`` inline (``[t, x, y]`` rows, with ``id`` and ``radius``; what
    :func:`track_to_table` writes). Both take ``offset``, ``time_offset``, ``rotation_deg`` and
    ``time_scale``. A track present at the scenario's ``t = 0`` must not overlap the rover's
    start.

    Raises
    ------
    TrackError
        Naming the scenario (or track file), the key (or line) and the reason.
    """
    if not isinstance(raw, list):
        raise TrackError(source, "tracks", "expected an array of tables ([[tracks]])")
    out: list[Track] = []
    for n, table in enumerate(raw):
        key = f"tracks[{n}]"
        if not isinstance(table, Mapping):
            raise TrackError(source, key, f"expected a table, got {type(table).__name__}")
        inline = "samples" in table
        if inline == ("file" in table):
            raise TrackError(source, key, "needs exactly one of file and samples")
        allowed = _INLINE_KEYS if inline else _FILE_KEYS
        for k in table:
            if k not in allowed:
                raise TrackError(
                    source, f"{key}.{k}", f"unknown key (allowed: {', '.join(allowed)})"
                )
        tracks = (_inline(table, source, key),) if inline else _from_file(table, source, key)
        common: dict[str, Any] = {}
        if "offset" in table:
            common["offset"] = _point(table["offset"], source, f"{key}.offset")
        for k in ("time_offset", "rotation_deg", "time_scale"):
            if k in table:
                common[k] = _number(table[k], source, f"{key}.{k}")
        if common.get("time_scale", 1.0) <= 0.0:
            raise TrackError(
                source, f"{key}.time_scale", f"must be > 0, got {common['time_scale']!r}"
            )
        for tr in tracks:
            tr = replace(tr, **common)
            if tr.radius < 0.0:
                raise TrackError(source, f"{key}.radius", f"must be >= 0 m, got {tr.radius!r}")
            check_start_overlap(tr, rover_xy, rover_radius, key)
            out.append(tr)
    return tuple(out)


def check_start_overlap(
    track: Track, rover_xy: tuple[float, float], rover_radius: float, key: str = "tracks"
) -> None:
    """Raise :class:`TrackError` if ``track`` is present at ``t = 0`` and overlaps the rover.

    The error names the track file and the line of the sample that starts the segment in
    which ``t = 0`` falls (for inline samples: the scenario and the table).
    """
    p = track.position_at(0.0)
    if p is None:
        return
    d = math.dist(p, rover_xy)
    if d >= track.radius + rover_radius:
        return
    tau = track.scenario_times()
    k = int(np.searchsorted(tau, 0.0, side="right")) - 1
    where = f"line {track.lines[max(k, 0)]}" if track.lines else f"{key}.samples[{max(k, 0)}]"
    raise TrackError(
        track.source or "<memory>",
        where,
        f"id {track.id} overlaps the rover at its first sample, t = 0 (distance {d:.6g} m < "
        f"radii sum {track.radius + rover_radius:.6g} m)",
    )


def track_to_table(track: Track) -> dict[str, Any]:
    """The inline ``[[tracks]]`` table of a track (what a saved scenario holds)."""
    out: dict[str, Any] = {"id": track.id, "radius": track.radius}
    if track.offset != (0.0, 0.0):
        out["offset"] = list(track.offset)
    if track.time_offset != 0.0:
        out["time_offset"] = track.time_offset
    if track.rotation_deg != 0.0:
        out["rotation_deg"] = track.rotation_deg
    if track.time_scale != 1.0:
        out["time_scale"] = track.time_scale
    out["samples"] = [[t, x, y] for t, (x, y) in zip(track.t, track.xy, strict=True)]
    return out
