# rl-baselines3-zoo hyper-parameters for the suite's two environments (TD3, thesis Table 5.3).
#
#   python -m rl_zoo3.train --algo td3 --env trajslam_bench/LowLevel-v0 --gym-packages trajslam_bench \
#       --conf-file trajslam_bench.zoo --vec-env subproc
#
# (from any folder: trajslam_bench.zoo serves this file; `trajslam-bench zoo-hyperparams` prints its path)
#
# The policy is the suite's own (trajslam_bench.agents.td3_policy): 1-D convolutions over
# the LIDAR, a small CNN over the uint8 occupancy grid, the landmark slots in the robot's
# frame pooled over their mask; it normalises its inputs itself, so VecNormalize stays off.
# VecNormalize would turn the uint8 grid into float z-scores (SB3 then no longer treats it
# as an image and flattens it) and the EKF state's metres into z-scores the robot-frame
# encoder cannot read. With SB3's MultiInputPolicy instead, normalise only the vector keys:
#   policy: 'MultiInputPolicy'
#   normalize: "dict(norm_obs=True, norm_reward=False, norm_obs_keys=['state', 'mask', 'lidar', 'sensing', 'prev_action'])"
# (high level: norm_obs_keys=['state', 'mask', 'lidar'], the grid stays uint8).
#
# learning_starts: Table 5.3's 50 random episodes of at most 10 trajectories.

trajslam_bench/LowLevel-v0:
  n_timesteps: !!float 3e4
  policy: 'trajslam_bench.agents.td3_policy.SharedEncoderTD3Policy'
  policy_kwargs: "dict(net_arch=[128, 128])"
  normalize: false
  n_envs: 2
  env_kwargs:
    scenario: 'wall-1'
    high: 'nearest-landmark'
    reward: 'c2'
  buffer_size: 30000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  learning_rate: !!float 4.375e-4
  learning_starts: 500
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  noise_type: 'normal'
  noise_std: 0.1
  train_freq: 1
  gradient_steps: 1

trajslam_bench/HighLevel-v0:
  n_timesteps: !!float 3e4
  policy: 'trajslam_bench.agents.td3_policy.SharedEncoderTD3Policy'
  policy_kwargs: "dict(net_arch=[128, 128])"
  normalize: false
  n_envs: 2
  env_kwargs:
    scenario: 'wall-1'
    low: 'shortest-path'
    reward: 'landmarks'
  buffer_size: 30000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  learning_rate: !!float 4.375e-4
  learning_starts: 500
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  noise_type: 'normal'
  noise_std: 0.1
  train_freq: 1
  gradient_steps: 1
