"""Reading the UTIAS Multi-Robot Cooperative Localization and Mapping (MRCLAM) datasets.

A dataset folder (``MRCLAM_Dataset1`` ... ``MRCLAM_Dataset9``) holds whitespace-separated
text files with ``#`` comment lines:

===============================  ===============================================
file                             columns
===============================  ===============================================
``Barcodes.dat``                 subject, barcode
``Landmark_Groundtruth.dat``     subject, x, y, x std-dev, y std-dev
``Robot<N>_Odometry.dat``        time, forward velocity, angular velocity
``Robot<N>_Measurement.dat``     time, barcode, range, bearing
``Robot<N>_Groundtruth.dat``     time, x, y, orientation
===============================  ===============================================

Subjects 1 to 5 are the robots, the others the landmarks. A measurement names the barcode it
read; :func:`read_utias` maps it to its subject through ``Barcodes.dat`` and keeps only
sightings of landmarks (those of the other robots, and of barcodes no subject has, are
dropped and counted). The landmark id of the log is the subject number. Times become
seconds since the robot's first odometry row; a measurement before it is dropped, and so
is any row after the window asked for (the truth keeps its last row before the first
odometry, so that the start pose can be interpolated).

From the command line: ``python -m trajslam_bench.logs.utias DATASET OUT [--robot N]
[--duration S] [--no-ids]`` writes the log (a folder of CSV files, or ``OUT.npz``).
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .format import LogError, RobotLog, write_log

__all__ = ["UtiasConversion", "read_utias", "main"]


@dataclass
class UtiasConversion:
    """A converted robot log and what was left out of it.

    Attributes:
        log: the :class:`~trajslam_bench.logs.RobotLog`.
        robot_sightings: measurements of other robots (dropped).
        unknown_barcodes: barcodes measured that no subject has, with their counts.
        outside_window: measurement rows before the first odometry or after the window.
    """

    log: RobotLog
    robot_sightings: int
    unknown_barcodes: dict[int, int]
    outside_window: int


def _table(path: Path, columns: int) -> np.ndarray:
    if not path.is_file():
        raise LogError(f"{path}: missing (a UTIAS MRCLAM dataset folder has Barcodes.dat, "
                       f"Landmark_Groundtruth.dat and Robot<N>_Odometry/_Measurement/_Groundtruth.dat)")
    rows = []
    with open(path) as f:
        for line_no, line in enumerate(f, 1):
            text = line.split("#", 1)[0].strip()
            if not text:
                continue
            fields = text.split()
            if len(fields) < columns:
                raise LogError(f"{path} line {line_no}: {len(fields)} fields, expected {columns}")
            try:
                rows.append([float(v) for v in fields[:columns]])
            except ValueError:
                raise LogError(f"{path} line {line_no}: {text!r} is not {columns} numbers") from None
    return np.asarray(rows, float).reshape(-1, columns)


def _strictly_increasing(rows: np.ndarray) -> np.ndarray:
    """Rows whose stamp exceeds every earlier one (repeated stamps keep the first)."""
    if len(rows) == 0:
        return rows
    keep = np.concatenate([[True], rows[1:, 0] > np.maximum.accumulate(rows[:-1, 0])])
    return rows[keep]


def read_utias(folder: str | os.PathLike, robot: int = 1, duration: float | None = None,
               ids: bool = True) -> UtiasConversion:
    """Convert one robot of a UTIAS MRCLAM dataset folder to a log.

    Args:
        folder: the dataset folder.
        robot: which robot (the ``N`` of ``Robot<N>_*.dat``).
        duration: keep the first ``duration`` seconds from the first odometry (``None``: all).
        ids: keep each measurement's landmark id (``False``: the log has no ids, for
            association by distance).

    Raises:
        LogError: a file is missing or not in the format (the message names it).
    """
    folder = Path(folder)
    barcodes = _table(folder / "Barcodes.dat", 2).astype(np.int64)
    landmarks = _table(folder / "Landmark_Groundtruth.dat", 3)
    odometry = _strictly_increasing(_table(folder / f"Robot{robot}_Odometry.dat", 3))
    measurements = _table(folder / f"Robot{robot}_Measurement.dat", 4)
    truth = _strictly_increasing(_table(folder / f"Robot{robot}_Groundtruth.dat", 4))
    if len(odometry) == 0:
        raise LogError(f"{folder / f'Robot{robot}_Odometry.dat'}: no odometry rows")
    t0 = float(odometry[0, 0])
    end = np.inf if duration is None else t0 + float(duration)
    odometry = odometry[odometry[:, 0] <= end]
    # the truth row at or before the first odometry is kept, so the start pose can be
    # interpolated there
    first = max(int(np.searchsorted(truth[:, 0], t0, side="right")) - 1, 0)
    truth = truth[first:][truth[first:, 0] <= end]

    subject_of = {int(b): int(s) for s, b in barcodes}
    landmark_ids = {int(s) for s in landmarks[:, 0]}
    subjects = np.array([subject_of.get(int(b), -1) for b in measurements[:, 1]], np.int64)
    unknown = measurements[subjects < 0, 1].astype(np.int64)
    unknown_counts = {int(b): int(c) for b, c in zip(*np.unique(unknown, return_counts=True), strict=True)}
    is_landmark = np.array([s in landmark_ids for s in subjects.tolist()], bool)
    robot_sightings = int(np.sum(~is_landmark & (subjects >= 0)))
    in_window = (measurements[:, 0] >= t0) & (measurements[:, 0] <= end)
    keep = is_landmark & in_window
    outside = int(np.sum(is_landmark & ~in_window))
    m = measurements[keep]
    order = np.argsort(m[:, 0], kind="stable")
    m, lm_ids = m[order], subjects[keep][order]

    log = RobotLog(odometry=odometry - [t0, 0.0, 0.0],
                   measurements=np.stack([m[:, 0] - t0, m[:, 2], m[:, 3]], axis=-1),
                   measurement_ids=lm_ids if ids else None,
                   truth=truth - [t0, 0.0, 0.0, 0.0] if len(truth) else None,
                   landmarks=landmarks[:, :3], source=f"{folder} robot {robot}")
    return UtiasConversion(log, robot_sightings, unknown_counts, outside)


def main(argv: list[str] | None = None) -> int:
    """``python -m trajslam_bench.logs.utias DATASET OUT``: convert, print what was dropped."""
    parser = argparse.ArgumentParser(prog="python -m trajslam_bench.logs.utias",
                                     description="Convert one robot of a UTIAS MRCLAM dataset folder to a log "
                                                 "(trajslam_bench.logs layout) for 'trajslam-bench filter'.")
    parser.add_argument("dataset", help="the MRCLAM_DatasetN folder")
    parser.add_argument("out", help="the log to write: a folder of CSV files, or a path ending in .npz")
    parser.add_argument("--robot", type=int, default=1, help="robot number 1..5 (default 1)")
    parser.add_argument("--duration", type=float, help="keep the first S seconds (default: all)")
    parser.add_argument("--no-ids", action="store_true",
                        help="leave the landmark ids out of the measurements (association by distance)")
    args = parser.parse_args(argv)
    try:
        conv = read_utias(args.dataset, args.robot, args.duration, ids=not args.no_ids)
    except LogError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    path = write_log(conv.log, args.out)
    log = conv.log
    print(f"wrote {path}: {len(log.odometry)} odometry rows over {log.odometry[-1, 0]:.1f} s, "
          f"{len(log.measurements)} landmark sightings, {0 if log.truth is None else len(log.truth)} truth rows, "
          f"{0 if log.landmarks is None else len(log.landmarks)} landmarks; dropped {conv.robot_sightings} "
          f"sightings of robots, {sum(conv.unknown_barcodes.values())} of unknown barcodes "
          f"{sorted(conv.unknown_barcodes)}, {conv.outside_window} outside the window")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
