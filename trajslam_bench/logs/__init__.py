"""The filter and the mapper on a recorded log: a robot's, or one written from the simulator.

::

    from trajslam_bench.logs import read_log, run_log, log_picture

    log = read_log("my_run/")                       # odometry.csv, measurements.csv, ... or a .npz
    run = run_log(log, Q_density=[[1e-3, 0], [0, 2.5e-4]], R=[[0.002, 0], [0, 0.00017]])
    print(run.summary())                            # RMSE against the log's truth, if any
    log_picture(run).save("map.png")                # grid, paths, landmarks with 95 % ellipses

The layout is in :mod:`.format`, the processing order and the scores in :mod:`.runner`;
``trajslam-bench filter LOG`` is the same from the command line.
"""

from .format import TABLES, LogError, RobotLog, read_log, write_log
from .picture import log_picture
from .runner import LogRun, run_log

__all__ = ["RobotLog", "LogError", "read_log", "write_log", "TABLES", "run_log", "LogRun", "log_picture"]
