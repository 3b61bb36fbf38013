"""Training the suite's TD3 agents (``trajslam-bench train``); nothing in the loop imports this package.

* :mod:`~trajslam_bench.training.config`: :class:`TrainConfig`, Table 5.3 defaults, the
  command line that reproduces a run.
* :mod:`~trajslam_bench.training.envs`: which episodes each worker plays (the training seed's
  sequence, held-out evaluation seeds).
* :mod:`~trajslam_bench.training.train`: :func:`train` (progress bar, evaluation, TensorBoard,
  CSV logs, checkpoints and ``resume``, NaN guard, the manifest).
* :mod:`~trajslam_bench.training.curves`: the CSV logs and the learning-curve plot.

The networks themselves live with the agents, in :mod:`trajslam_bench.agents.td3_policy`.
"""

from trajslam_bench.training.config import DEFAULT_PARTNER, DEFAULT_REWARD, TABLE_5_3, TrainConfig
from trajslam_bench.training.train import TrainingError, TrainResult, evaluate_policy, latest_checkpoint, train

__all__ = ["TrainConfig", "DEFAULT_PARTNER", "DEFAULT_REWARD", "TABLE_5_3", "train", "TrainingError", "TrainResult",
           "evaluate_policy", "latest_checkpoint"]
