"""The log layout: timestamped odometry, range-bearing measurements, scans and ground truth.

A log is a folder of CSV files or one ``.npz`` file holding the same tables. Times are in
seconds (any origin), lengths in metres, angles in radians, velocities in m/s and rad/s.

=====================  ============================  ========================================
table (CSV file)       columns                       meaning of a row
=====================  ============================  ========================================
``odometry.csv``       ``t, v, w``                   the robot's velocity measured at ``t``,
(required)                                           held until the next odometry row
                                                     (zero-order hold); stamps increase
``measurements.csv``   ``t, range, bearing[, id]``   one landmark seen at ``t`` (bearing in
                                                     the robot frame); rows sharing a stamp
                                                     are one sensor reading; ``id`` the
                                                     landmark's id when known (-1: unknown)
``scans.csv``          ``t, angle, range``           one LIDAR ray at ``t`` (angle in the
                                                     robot frame); a scan's rays are
                                                     consecutive rows with the same stamp; a
                                                     ray at the maximum range hit nothing
``truth.csv``          ``t, x, y, theta``            the true pose at ``t`` (for scoring)
``landmarks.csv``      ``id, x, y``                  a true landmark position (for scoring)
=====================  ============================  ========================================

Each CSV starts with a header naming its columns (any order). In an ``.npz`` the column
``c`` of table ``name`` is the 1-D array ``"name.c"`` (``"odometry.t"``,
``"measurements.bearing"``, ...). Stamps of measurements and scans must not decrease nor
come before the first odometry; every number must be finite; the CSV files are
comma-separated; a log with ``landmarks.csv`` has a row for every id its measurements name.
Anything else (an unknown file, table or column, a missing column, a value that is not a
number, NaN or inf, a timestamp going backwards, a range <= 0, odometry with a header and no
rows, a measurement id missing from ``landmarks.csv``, a whitespace- or semicolon-separated
file, an empty or unreadable ``.npz``) raises :class:`LogError` naming the file, the row and
the field where there is one, before anything is run.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["LogError", "RobotLog", "read_log", "write_log", "TABLES"]

#: table -> (required columns, optional columns)
TABLES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "odometry": (("t", "v", "w"), ()),
    "measurements": (("t", "range", "bearing"), ("id",)),
    "scans": (("t", "angle", "range"), ()),
    "truth": (("t", "x", "y", "theta"), ()),
    "landmarks": (("id", "x", "y"), ()),
}
_INTEGER_COLUMNS = {("measurements", "id"), ("landmarks", "id")}
_TWO_PI = 2.0 * math.pi


class LogError(ValueError):
    """A log that does not follow the layout; the message names the file, row and field."""


@dataclass
class _Table:
    name: str
    columns: dict[str, np.ndarray]
    source: str
    lines: np.ndarray | None = None  # CSV line of each row (1 = the header)

    def where(self, row: int, column: str) -> str:
        place = f"line {int(self.lines[row])}" if self.lines is not None else f"row {row}"
        return f"{self.source} {place}, field {column!r}"

    def __len__(self) -> int:
        return len(next(iter(self.columns.values())))


@dataclass
class RobotLog:
    """A validated log (see the module docstring for the layout).

    Attributes:
        odometry: ``(N, 3)`` rows ``t, v, w``.
        measurements: ``(M, 3)`` rows ``t, range, bearing``.
        measurement_ids: ``(M,)`` landmark ids, -1 where unknown.
        scans: ``(K, 3)`` rows ``t, angle, range``.
        truth: ``(T, 4)`` rows ``t, x, y, theta``, or ``None``.
        landmarks: ``(L, 3)`` rows ``id, x, y``, or ``None``.
        source: where the log was read from (for messages).
    """

    odometry: np.ndarray
    measurements: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    measurement_ids: np.ndarray | None = None
    scans: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    truth: np.ndarray | None = None
    landmarks: np.ndarray | None = None
    source: str = "log"

    def __post_init__(self) -> None:
        tables = {"odometry": self.odometry, "measurements": self.measurements, "scans": self.scans}
        if self.truth is not None:
            tables["truth"] = self.truth
        if self.landmarks is not None:
            tables["landmarks"] = self.landmarks
        parsed = {}
        for name, rows in tables.items():
            cols = TABLES[name][0]
            arr = np.asarray(rows, dtype=float)
            if arr.size == 0:
                arr = arr.reshape(0, len(cols))
            if arr.ndim != 2 or arr.shape[1] != len(cols):
                raise LogError(f"{self.source}: {name} must have shape (n, {len(cols)}) for columns {cols}, "
                               f"got {arr.shape}")
            parsed[name] = _Table(name, {c: arr[:, i] for i, c in enumerate(cols)}, f"{self.source} {name}")
        m = len(parsed["measurements"])
        ids = np.full(m, -1.0) if self.measurement_ids is None else np.asarray(self.measurement_ids, float)
        if ids.shape != (m,):
            raise LogError(f"{self.source}: measurement_ids must have shape ({m},), got {ids.shape}")
        parsed["measurements"].columns["id"] = ids
        _validate(parsed)
        self._set(parsed)

    def _set(self, tables: dict[str, _Table]) -> None:
        def stack(name):
            t = tables[name]
            return np.stack([t.columns[c] for c in TABLES[name][0]], axis=-1)

        self.odometry = stack("odometry")
        self.measurements = stack("measurements")
        self.measurement_ids = tables["measurements"].columns["id"].astype(np.int64)
        self.scans = stack("scans")
        self.truth = stack("truth") if "truth" in tables else None
        self.landmarks = stack("landmarks") if "landmarks" in tables else None

    @classmethod
    def _from_tables(cls, tables: dict[str, _Table], source: str) -> RobotLog:
        _validate(tables)
        log = cls.__new__(cls)
        log.source = source
        for name in ("measurements", "scans"):
            if name not in tables:
                cols = TABLES[name][0]
                tables[name] = _Table(name, {c: np.empty(0) for c in cols}, f"{source} {name}")
        if "id" not in tables["measurements"].columns:
            tables["measurements"].columns["id"] = np.full(len(tables["measurements"]), -1.0)
        log._set(tables)
        return log

    @property
    def ids(self) -> np.ndarray:
        """``(M,)`` landmark ids of the measurements, -1 where unknown (:attr:`measurement_ids`,
        which construction always fills)."""
        if self.measurement_ids is None:
            raise LogError(f"{self.source}: the log has no measurement ids")
        return self.measurement_ids

    @property
    def has_ids(self) -> bool:
        """Whether any measurement carries a landmark id."""
        return bool(np.any(self.ids >= 0))

    @property
    def start(self) -> float:
        """The first odometry stamp: the time the filter starts at."""
        return float(self.odometry[0, 0])

    def scan_groups(self) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """``(t, angles, ranges)`` of every scan (consecutive rows sharing a stamp)."""
        if len(self.scans) == 0:
            return []
        t = self.scans[:, 0]
        cuts = np.flatnonzero(np.diff(t) != 0) + 1
        return [(float(g[0, 0]), g[:, 1].copy(), g[:, 2].copy()) for g in np.split(self.scans, cuts)]

    def measurement_groups(self) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """``(t, (k, 2) range-bearing rows, (k,) ids)`` of every stamp with measurements."""
        if len(self.measurements) == 0:
            return []
        t = self.measurements[:, 0]
        cuts = np.flatnonzero(np.diff(t) != 0) + 1
        bounds = zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [len(t)]]), strict=False)
        return [(float(t[a]), self.measurements[a:b, 1:].copy(), self.ids[a:b].copy())
                for a, b in bounds]


# ---------------------------------------------------------------- validation
def _validate(tables: dict[str, _Table]) -> None:
    if "odometry" not in tables:
        source = next(iter(tables.values())).source if tables else "log"
        raise LogError(f"{source}: the log has no odometry (odometry.csv / 'odometry.*' with at least one row)")
    if len(tables["odometry"]) == 0:
        raise LogError(f"{tables['odometry'].source}: no odometry rows (only a header?); the log needs at least one")
    for table in tables.values():
        for column, values in table.columns.items():
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                i = int(bad[0])
                raise LogError(f"{table.where(i, column)}: {float(values[i])} is not a finite number")
            if (table.name, column) in _INTEGER_COLUMNS:
                bad = np.flatnonzero((values != np.round(values)) | (values < -1))
                if bad.size:
                    i = int(bad[0])
                    raise LogError(f"{table.where(i, column)}: {float(values[i])} is not a landmark id "
                                   f"(an integer >= 0, or -1 for unknown)")
    odo = tables["odometry"]
    _increasing(odo, strict=True)
    t0 = float(odo.columns["t"][0])
    for name in ("measurements", "scans"):
        if name in tables and len(tables[name]):
            table = tables[name]
            _increasing(table, strict=False)
            early = np.flatnonzero(table.columns["t"] < t0)
            if early.size:
                i = int(early[0])
                raise LogError(f"{table.where(i, 't')}: {name[:-1]} at t={float(table.columns['t'][i])!r} comes "
                               f"before the first odometry (t={t0!r})")
    if "measurements" in tables:
        m = tables["measurements"]
        _check(m, "range", m.columns["range"] > 0, "must be > 0")
        _check(m, "bearing", np.abs(m.columns["bearing"]) <= _TWO_PI, "must be within [-2 pi, 2 pi]")
    if "scans" in tables:
        s = tables["scans"]
        _check(s, "range", s.columns["range"] >= 0, "must be >= 0")
    if "truth" in tables and len(tables["truth"]):
        _increasing(tables["truth"], strict=True)
    if "landmarks" in tables and len(tables["landmarks"]):
        lm = tables["landmarks"]
        ids = lm.columns["id"]
        _check(lm, "id", ids >= 0, "must be >= 0")
        _, first, counts = np.unique(ids, return_index=True, return_counts=True)
        if np.any(counts > 1):
            dup = ids[first[counts > 1][0]]
            i = int(np.flatnonzero(ids == dup)[1])
            raise LogError(f"{lm.where(i, 'id')}: landmark id {int(dup)} appears more than once")
        if "measurements" in tables and "id" in tables["measurements"].columns:
            m = tables["measurements"]
            seen = m.columns["id"]
            unknown = np.flatnonzero((seen >= 0) & ~np.isin(seen, ids))
            if unknown.size:
                names = sorted({int(v) for v in seen[unknown]})
                raise LogError(f"{m.where(int(unknown[0]), 'id')}: landmark id(s) {names} of {unknown.size} "
                               f"measurement(s) are not in {lm.source} (ids {sorted(int(v) for v in ids)})")


def _check(table: _Table, column: str, ok: np.ndarray, message: str) -> None:
    bad = np.flatnonzero(~ok)
    if bad.size:
        i = int(bad[0])
        raise LogError(f"{table.where(i, column)}: {float(table.columns[column][i])!r} {message}")


def _increasing(table: _Table, strict: bool) -> None:
    t = table.columns["t"].tolist()
    d = np.diff(t)
    bad = np.flatnonzero(d <= 0 if strict else d < 0)
    if bad.size:
        i = int(bad[0]) + 1
        if d[i - 1] < 0:
            raise LogError(f"{table.where(i, 't')}: timestamp {t[i]!r} goes backwards (previous row: {t[i - 1]!r})")
        raise LogError(f"{table.where(i, 't')}: timestamp {t[i]!r} repeats the previous row's "
                       f"(one {table.name} row per stamp)")


# ---------------------------------------------------------------- reading
def read_log(path: str | os.PathLike) -> RobotLog:
    """Read and validate a log: a folder of CSV files or an ``.npz`` file (module docstring).

    Raises:
        LogError: the layout is not followed (message names file, row and field).
        OSError: the path cannot be read.
    """
    path = Path(path)
    if path.is_dir():
        return _read_csv_folder(path)
    if not path.exists():
        raise LogError(f"{path}: no such log (a folder of CSV files or an .npz file)")
    if path.suffix.lower() == ".npz":
        return _read_npz(path)
    raise LogError(f"{path}: a log is a folder of CSV files or an .npz file")


def _read_csv_folder(folder: Path) -> RobotLog:
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".csv")
    tables = {}
    for p in files:
        name = p.stem
        if name not in TABLES:
            raise LogError(f"{p}: unknown file in the log; the tables are "
                           f"{', '.join(n + '.csv' for n in TABLES)}")
        tables[name] = _read_csv(p, name)
    if "odometry" not in tables:
        raise LogError(f"{folder}: the log has no odometry.csv")
    return RobotLog._from_tables(tables, str(folder))


def _read_csv(path: Path, name: str) -> _Table:
    required, optional = TABLES[name]
    with open(path, newline="") as f:
        reader = csv.reader(f)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise LogError(f"{path}: empty file; the first line must name the columns {', '.join(required)}") from None
        known = required + optional
        for h in header:
            if h not in known and any(sep in h for sep in (" ", "\t", ";")):
                raise LogError(f"{path} line 1: the header {h!r} is one field: the file looks separated by "
                               f"{'semicolons' if ';' in h else 'whitespace'}; the log's CSV files are "
                               f"comma-separated ({','.join(required)})")
            if h not in known:
                also = f" (and optionally {', '.join(optional)})" if optional else ""
                raise LogError(f"{path} line 1: unknown column {h!r}; {name}.csv has the columns "
                               f"{', '.join(required)}{also}")
        if len(set(header)) != len(header):
            raise LogError(f"{path} line 1: a column is named twice ({header})")
        missing = [c for c in required if c not in header]
        if missing:
            raise LogError(f"{path} line 1: missing column(s) {', '.join(missing)}")
        values: list[list[float]] = []
        lines: list[int] = []
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(header):
                raise LogError(f"{path} line {line}: {len(row)} fields where the header has {len(header)}")
            parsed = []
            for column, cell in zip(header, row, strict=False):
                cell = cell.strip()
                if column == "id" and cell == "":
                    parsed.append(-1.0)
                    continue
                try:
                    parsed.append(float(cell))
                except ValueError:
                    raise LogError(f"{path} line {line}, field {column!r}: {cell!r} is not a number") from None
            values.append(parsed)
            lines.append(line)
    arr = np.asarray(values, float).reshape(-1, len(header))
    return _Table(name, {c: arr[:, i].copy() for i, c in enumerate(header)}, str(path), np.asarray(lines))


def _read_npz(path: Path) -> RobotLog:
    if path.stat().st_size == 0:
        raise LogError(f"{path}: empty file (0 bytes), not an .npz archive")
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise LogError(f"{path}: not a readable .npz file ({exc})") from None
    if not hasattr(data, "files"):  # np.load gives a plain array for a .npy saved under this name
        raise LogError(f"{path}: a single array (.npy), not an .npz archive of the log's tables")
    with data:
        grouped: dict[str, dict[str, np.ndarray]] = {}
        for key in data.files:
            name, _, column = key.partition(".")
            if name not in TABLES or not column:
                raise LogError(f"{path}: unknown array {key!r}; arrays are named 'table.column' with the tables "
                               f"{', '.join(TABLES)}")
            required, optional = TABLES[name]
            if column not in required + optional:
                raise LogError(f"{path}: unknown column {column!r} of table {name!r} (array {key!r}); {name} has "
                               f"the columns {', '.join(required + optional)}")
            arr = data[key]
            if arr.ndim != 1:
                raise LogError(f"{path}: array {key!r} must be 1-D, got shape {arr.shape}")
            if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
                raise LogError(f"{path}: array {key!r} must hold numbers, got dtype {arr.dtype}")
            grouped.setdefault(name, {})[column] = arr.astype(float)
    tables = {}
    for name, columns in grouped.items():
        missing = [c for c in TABLES[name][0] if c not in columns]
        if missing:
            raise LogError(f"{path}: table {name!r} lacks the column(s) {', '.join(missing)}")
        lengths = {c: len(v) for c, v in columns.items()}
        if len(set(lengths.values())) > 1:
            raise LogError(f"{path}: the columns of table {name!r} differ in length: {lengths}")
        tables[name] = _Table(name, columns, f"{path} {name}")
    if "odometry" not in tables:
        raise LogError(f"{path}: the log has no odometry ('odometry.t', 'odometry.v', 'odometry.w')")
    return RobotLog._from_tables(tables, str(path))


# ---------------------------------------------------------------- writing
def write_log(log: RobotLog, path: str | os.PathLike) -> Path:
    """Write ``log`` as an ``.npz`` (a path ending in ``.npz``) or a folder of CSV files."""
    path = Path(path)
    tables = {"odometry": log.odometry, "measurements": log.measurements, "scans": log.scans,
              "truth": log.truth, "landmarks": log.landmarks}
    columns = {}
    for name, rows in tables.items():
        if rows is None or (name in ("measurements", "scans") and len(rows) == 0):
            continue
        for i, c in enumerate(TABLES[name][0]):
            columns[f"{name}.{c}"] = np.asarray(rows, float)[:, i]
        if name == "measurements" and log.has_ids:
            columns["measurements.id"] = log.ids.astype(np.int64)
    if path.suffix.lower() == ".npz":
        path.parent.mkdir(parents=True, exist_ok=True)
        # numpy's stub lets a ``**`` mapping reach ``allow_pickle``: the keys here are column names
        np.savez_compressed(path, **columns)  # type: ignore[arg-type]
        return path
    path.mkdir(parents=True, exist_ok=True)
    by_table: dict[str, list[str]] = {}
    for key in columns:
        name, _, c = key.partition(".")
        by_table.setdefault(name, []).append(c)
    for name, cols in by_table.items():
        with open(path / f"{name}.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(cols)
            data = [columns[f"{name}.{c}"] for c in cols]
            for row in zip(*data, strict=False):
                writer.writerow([str(int(v)) if c == "id" else repr(float(v)) for c, v in zip(cols, row, strict=False)])
    return path
