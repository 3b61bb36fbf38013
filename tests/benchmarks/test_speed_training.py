"""Training throughput of the suite's TD3 agents (pytest-benchmark).

Run: ``python -m pytest tests/benchmarks/test_speed_training.py --benchmark-enable --benchmark-only``.

Per level: the environment steps alone (``SubprocVecEnv`` of two workers, random actions,
no gradient), one TD3 gradient step of the suite's networks (batch 256, Table 5.3), and
the two together as training runs them (one vector step of two transitions, then one
gradient step). ``extra_info`` holds steps per second.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from stable_baselines3 import TD3

from trajslam_bench.training import TrainConfig
from trajslam_bench.training.envs import make_vec_env
from trajslam_bench.training.train import _make_model

LEVELS = {"low": "wall-1", "high": "wall-1"}


@pytest.fixture(scope="module", params=["low", "high"])
def setup(request, tmp_path_factory):
    level = request.param
    th.set_num_threads(1)
    cfg = TrainConfig(level, LEVELS[level], 2000, str(tmp_path_factory.mktemp(level)), learning_starts_episodes=0)
    venv = make_vec_env(level, cfg.env_options(), cfg.seed, cfg.n_envs)
    yield level, venv, _model_with_transitions(cfg, venv, tmp_path_factory.mktemp("tb"))
    venv.close()


def _model_with_transitions(cfg: TrainConfig, venv, tb) -> TD3:
    """The training run's model with 8 vector steps of real transitions in its replay buffer
    (a batch samples them with replacement)."""
    model: TD3 = _make_model(cfg, venv, tb)
    model._setup_learn(10, None)
    obs = venv.reset()
    for _ in range(8):
        actions = np.stack([venv.action_space.sample() for _ in range(venv.num_envs)])
        new, rewards, dones, infos = venv.step(actions)
        model.replay_buffer.add(obs, new, actions, rewards, dones, infos)
        obs = new
    return model


def _vector_step(venv):
    venv.step(np.stack([venv.action_space.sample() for _ in range(venv.num_envs)]))


def test_env_steps_without_gradient_updates(benchmark, setup):
    level, venv, _ = setup
    benchmark.group = f"TD3 training throughput ({level} level)"
    benchmark.pedantic(_vector_step, args=(venv,), rounds=10, iterations=1)
    if benchmark.stats is not None:
        benchmark.extra_info["env_steps_per_s"] = venv.num_envs / benchmark.stats.stats.median


def test_one_gradient_step(benchmark, setup):
    level, _, model = setup
    benchmark.group = f"TD3 training throughput ({level} level)"
    benchmark.pedantic(lambda: model.train(gradient_steps=1, batch_size=256), rounds=10, iterations=1)
    if benchmark.stats is not None:
        benchmark.extra_info["ms_per_gradient_step"] = 1000 * benchmark.stats.stats.median


def test_env_steps_with_gradient_updates(benchmark, setup):
    level, venv, model = setup
    benchmark.group = f"TD3 training throughput ({level} level)"

    def step_and_train():
        _vector_step(venv)
        model.train(gradient_steps=1, batch_size=256)

    benchmark.pedantic(step_and_train, rounds=10, iterations=1)
    if benchmark.stats is not None:
        benchmark.extra_info["env_steps_per_s"] = venv.num_envs / benchmark.stats.stats.median


@pytest.mark.parametrize("grid_pool", [1, 2])
def test_one_gradient_step_high_level_map_view(benchmark, tmp_path, grid_pool):
    """One high-level gradient step on the 8-channel map view: the thesis's first layer (1) against
    the pooled one (2, a quarter of that layer's work). As training runs it: one thread, the
    allocator keeping its large freed blocks (which then holds for the rest of the process)."""
    from trajslam_bench.training.allocator import keep_freed_memory

    keep_freed_memory()
    th.set_num_threads(1)
    benchmark.group = "TD3 gradient step (high level, map view)"
    cfg = TrainConfig("high", "wall-1", 2000, str(tmp_path / "run"), learning_starts_episodes=0, n_envs=1,
                      grid_pool=grid_pool, env_kwargs={"grid_view": "maps"})
    venv = make_vec_env("high", cfg.env_options(), cfg.seed, cfg.n_envs)
    try:
        model = _model_with_transitions(cfg, venv, tmp_path / "tb")
        benchmark.pedantic(lambda: model.train(gradient_steps=1, batch_size=256), rounds=12, warmup_rounds=2,
                           iterations=1)
        if benchmark.stats is not None:
            benchmark.extra_info["ms_per_gradient_step"] = 1000 * benchmark.stats.stats.median
    finally:
        venv.close()
