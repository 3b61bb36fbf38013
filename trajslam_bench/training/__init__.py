"""Training the suite's TD3 agents (``trajslam-bench train``); nothing in the loop imports this package.

* :mod:`~trajslam_bench.training.config`: :class:`TrainConfig`, Table 5.3 defaults, the
  command line that reproduces a run.
* :mod:`~trajslam_bench.training.envs`: which episodes each worker plays (the training seed's
  sequence, held-out evaluation seeds).
* :mod:`~trajslam_bench.training.options`: the ``train`` command line, generated from the
  fields of :class:`TrainConfig`.
* :mod:`~trajslam_bench.training.train`: :func:`train`, which puts together
  :mod:`~trajslam_bench.training.prior_td3` (TD3 with the action prior),
  :mod:`~trajslam_bench.training.callbacks` (progress bar, evaluation, TensorBoard, CSV logs,
  checkpoints), :mod:`~trajslam_bench.training.checkpoints` (``resume``),
  :mod:`~trajslam_bench.training.checks` (the NaN guard) and
  :mod:`~trajslam_bench.training.manifest`.
* :mod:`~trajslam_bench.training.curves`: the CSV logs and the learning-curve plot.

Importing the package imports neither the simulator nor Stable-Baselines3 (the modules
that need them are imported when training starts), so that building the command line,
which reads :class:`TrainConfig`, stays quick.

The networks themselves live with the agents, in :mod:`trajslam_bench.agents.td3_policy`.
"""

from trajslam_bench.training.checkpoints import TrainingError, latest_checkpoint
from trajslam_bench.training.config import DEFAULT_PARTNER, DEFAULT_REWARD, TABLE_5_3, TrainConfig
from trajslam_bench.training.evaluation import evaluate_policy
from trajslam_bench.training.train import TrainResult, train

__all__ = ["TrainConfig", "DEFAULT_PARTNER", "DEFAULT_REWARD", "TABLE_5_3", "train", "TrainingError", "TrainResult",
           "evaluate_policy", "latest_checkpoint"]
