"""TD3 training on the real environments with tiny budgets: outputs, reload, resume, NaN guards, the zoo."""

from __future__ import annotations

import csv
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import TD3

import trajslam_bench
from trajslam_bench.agents.sb3_policy import SB3Policy
from trajslam_bench.cli import build_parser
from trajslam_bench.envs import HighLevelEnv, LowLevelEnv
from trajslam_bench.seeding import episode_seed
from trajslam_bench.training import TrainConfig, TrainingError, latest_checkpoint, train
from trajslam_bench.training.envs import EpisodeSequence, held_out_seeds, make_vec_env
from trajslam_bench.training.checks import FiniteCheck
from trajslam_bench.training.train import config_from_args, train_from_args

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(learning_starts_episodes=1, batch_size=8, eval_every=4, eval_episodes=1, checkpoint_every=4,
            features_dim=16, net_arch=(16,), env_kwargs={"n_trajectories": 2})


def _config(tmp_path, level, steps=6, **kw) -> TrainConfig:
    scenario = "landmarks-15" if level == "low" else "wall-1"
    return TrainConfig(level, scenario, steps, str(tmp_path / f"run-{level}"), **{"n_envs": 1, **TINY, **kw})


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One tiny training run per level, shared by the tests that only read it (copy it to change it)."""
    runs = {}

    def get(level: str) -> Path:
        if level not in runs:
            runs[level] = train(_config(tmp_path_factory.mktemp(f"trained-{level}"), level), progress=False)
        return runs[level]
    return get


def _copy(result, tmp_path) -> TrainConfig:
    dst = tmp_path / "copy"
    shutil.copytree(result.out, dst)
    cfg = TrainConfig.from_dict(json.loads((dst / "manifest.json").read_text())["config"])
    cfg.out = str(dst)
    state = json.loads((dst / "checkpoints" / "latest.json").read_text())
    state["config"]["out"] = str(dst)
    (dst / "checkpoints" / "latest.json").write_text(json.dumps(state))
    return cfg


@pytest.mark.parametrize("level", ["low", "high"])
@pytest.mark.slow
def test_train_writes_a_loadable_agent_that_acts_like_the_saved_model(trained, tmp_path, level):
    result = trained(level)
    out = result.out
    for f in ("model.zip", "manifest.json", "learning_curve.png", "progress.csv", "eval.csv"):
        assert (out / f).is_file(), f
    assert list((out / "tensorboard").rglob("events.out.tfevents.*"))
    m = json.loads((out / "manifest.json").read_text())
    assert m["level"] == level and m["name"] == "td3" and m["steps"] == result.steps == 6
    assert m["seed"] == 1 and m["partner"] == ("nearest-landmark" if level == "low" else "shortest-path")
    for key in ("scenario", "reward", "wall_time_s", "commit", "observation_fingerprint", "eval", "throughput",
                "command", "sha256"):
        assert key in m, key
    assert m["environment"]["packages"]["stable-baselines3"] and m["environment"]["cpu"]["torch_capability"]
    # the best held-out evaluation's model is kept beside the final one (SB3 EvalCallback's best_model)
    scores = [float(r["rmse_landmarks" if level == "low" else "coverage"])
              for r in csv.DictReader((out / "eval.csv").open())]
    best = min(scores) if level == "low" else max(scores)
    assert m["best_eval"]["score"] == pytest.approx(best, rel=1e-5) and m["best_eval"]["weights"] == "best_model.zip"
    assert 0 < m["best_eval"]["step"] <= m["steps"]
    TD3.load(out / "best_model.zip")
    # the manifest's command parses back into the same configuration
    args = build_parser().parse_args(m["command"].split()[1:])
    assert TrainConfig.from_dict(m["config"]).differences(config_from_args(args)) == {}

    agent = SB3Policy(out / "model.zip", out / "manifest.json")
    model = TD3.load(out / "model.zip")
    model.save(tmp_path / "again.zip")
    again = TD3.load(tmp_path / "again.zip")
    env = (LowLevelEnv if level == "low" else HighLevelEnv)(m["scenario"], n_trajectories=2)
    obs, _ = env.reset(seed=123456)
    for _ in range(2):
        a = agent.act(obs)
        saved = model.predict(obs, deterministic=True)[0].astype(float)
        # the agent acts through a float64 copy, rounded (agents/inference.py): the model's action to float32's digits
        np.testing.assert_allclose(a, saved, rtol=0, atol=1e-5)
        np.testing.assert_array_equal(saved, again.predict(obs, deterministic=True)[0].astype(float))
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break


@pytest.mark.slow
def test_resume_continues_the_step_count_the_logs_and_the_episode_sequence(tmp_path):
    cfg = _config(tmp_path, "low", steps=6, n_envs=2, eval_every=100)
    train(cfg, progress=False)
    state = latest_checkpoint(cfg.out)
    assert state["num_timesteps"] == 6
    rows = (Path(cfg.out) / "progress.csv").read_text().splitlines()[1:]
    cfg.steps = 10
    result = train(cfg, resume=True, progress=False)
    assert result.steps == 10 and TD3.load(result.model).num_timesteps == 10
    assert latest_checkpoint(cfg.out)["num_timesteps"] == 10
    after = (Path(cfg.out) / "progress.csv").read_text().splitlines()[1:]
    assert after[: len(rows)] == rows and len(after) > len(rows)
    idx = [int(r.split(",")[3]) for r in after]
    assert len(set(idx)) == len(idx)  # no episode of the sequence is played twice
    manifest = json.loads((Path(cfg.out) / "manifest.json").read_text())
    assert manifest["steps"] == 10
    # each session of the run: where it started and from which code
    assert [s["from_step"] for s in manifest["sessions"]] == [0, 6]
    assert all(s["commit"] == manifest["commit"] and s["started"] for s in manifest["sessions"])


@pytest.mark.slow  # runs episodes in worker processes or trains
def test_keep_models_keeps_every_checkpoint_s_model_where_select_finds_the_run_s_manifest(tmp_path):
    from trajslam_bench.bench.register import training_manifest_beside

    cfg = _config(tmp_path, "low", steps=8, eval_every=100, keep_models=True)
    result = train(cfg, progress=False)
    kept = sorted((Path(cfg.out) / "models").glob("*.zip"))
    assert [p.name for p in kept] == ["step-000000004.zip", "step-000000008.zip"]
    assert [TD3.load(p).num_timesteps for p in kept] == [4, 8]
    assert len(list((Path(cfg.out) / "checkpoints").glob("step-*"))) == 1  # the checkpoints keep only the latest
    assert training_manifest_beside(kept[0]) == result.manifest
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    shutil.copy(kept[0], elsewhere / "step.zip")
    assert training_manifest_beside(elsewhere / "step.zip") is None


def test_resume_refuses_other_settings_and_a_missing_checkpoint(trained, tmp_path):
    with pytest.raises(TrainingError, match="no checkpoint"):
        train(_config(tmp_path, "low", steps=4), resume=True, progress=False)
    cfg = _copy(trained("low"), tmp_path)
    with pytest.raises(TrainingError, match="already holds a training run"):
        train(cfg, progress=False)
    cfg.learning_rate = 1e-3
    cfg.steps = 8
    with pytest.raises(TrainingError, match="learning_rate"):
        train(cfg, resume=True, progress=False)


@pytest.mark.slow
def test_a_killed_run_resumes_from_its_last_checkpoint(tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "trajslam_bench.cli", "train", "low", "landmarks-15", "--steps", "400", "--out",
           str(out), "--n-envs", "1", "--learning-starts-episodes", "1", "--batch-size", "8", "--features-dim", "16",
           "--net-arch", "16", "--eval-every", "1000", "--eval-episodes", "1", "--checkpoint-every", "3",
           "--env-option", "n_trajectories=2", "--quiet"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while time.time() < deadline and latest_checkpoint(out) is None:
        time.sleep(0.2)
    time.sleep(1.0)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    state = latest_checkpoint(out)
    assert state is not None and state["num_timesteps"] >= 3
    done = state["num_timesteps"]
    args = build_parser().parse_args(cmd[3:] + ["--resume"])
    args.steps = done + 2
    result = train_from_args(args)
    assert result.steps == done + 2
    rows = (out / "progress.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == list(range(1, len(rows) + 1))


def test_nan_in_an_observation_stops_training_with_a_message(tmp_path):
    class Corrupt(gym.ObservationWrapper):
        def observation(self, obs):
            obs = dict(obs)
            obs["state"] = obs["state"].copy()
            obs["state"][0] = np.nan
            return obs

    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = FiniteCheck(DummyVecEnv([lambda: Corrupt(LowLevelEnv("landmarks-15", n_trajectories=2))]), tmp_path)
    with pytest.raises(TrainingError, match=r"NaN or inf\) in the observation 'state' of worker\(s\) \[0\]"):
        venv.reset()


@pytest.mark.slow  # trains: the module's tiny run, then a resume (about 3 s, the fast tier's longest test)
def test_nan_in_the_loss_stops_training_with_a_message(trained, tmp_path):
    import torch as th

    cfg = _copy(trained("low"), tmp_path)
    ckpt = Path(latest_checkpoint(cfg.out)["_folder"]) / "model.zip"
    model = TD3.load(ckpt)
    with th.no_grad():
        model.critic.qf0[0].weight.fill_(float("nan"))  # the Q head only: actions stay finite
    model.save(ckpt)
    cfg.steps = 8
    with pytest.raises(TrainingError, match="critic loss became nan"):
        train(cfg, resume=True, progress=False)


@pytest.mark.slow
def test_a_high_level_agent_trains_on_a_mixture_of_scenarios(tmp_path):
    # with the pooled first layer: it trains, and its checkpoint loads without unpickling
    config = TrainConfig("high", "wall-1+maze", 6, str(tmp_path / "mix"), n_envs=1, seed=2, grid_pool=2,
                         **{**TINY, "env_kwargs": {"n_trajectories": 2, "grid_view": "maps"}})
    result = train(config, progress=False)
    manifest = json.loads(Path(result.manifest).read_text())
    assert manifest["scenario"] == "wall-1+maze" and manifest["config"]["scenario"] == "wall-1+maze"
    assert manifest["hyperparameters"]["grid_pool"] == 2 and "--grid-pool 2" in manifest["command"]
    assert result.steps >= 6
    from trajslam_bench.agents.sb3_policy import load_policy

    policy = load_policy(Path(result.manifest).parent / manifest["weights"], "high", manifest=manifest)
    from trajslam_bench.agents.td3_policy import MeanPool2x2

    assert isinstance(policy.critic.features_extractor.grid[0], MeanPool2x2)
    # its replay buffer held the views pooled (the same gradient steps: tests/test_prior_td3.py)
    import pickle

    from trajslam_bench.training.replay import PooledMapsReplayBuffer

    state = latest_checkpoint(config.out)
    with open(Path(state["_folder"]) / "replay_buffer.pkl", "rb") as f:
        buffer = pickle.load(f)
    assert isinstance(buffer, PooledMapsReplayBuffer) and buffer.observations["grid"].shape[-2:] == (36, 36)
    # the training episodes came from both members: the sequence's seeds, drawn as the mixture draws
    from trajslam_bench.world.scenarios import get_scenario
    mix = get_scenario("wall-1+maze")
    played = {mix.member_of(episode_seed(config.seed, k)).name for k in range(result.episodes)}
    assert played == {"wall-1", "maze"}


@pytest.mark.slow
def test_overlapped_training_takes_every_update_while_the_environments_step(tmp_path):
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from trajslam_bench.training.overlap import OverlappedVecEnv
    from trajslam_bench.training.prior_td3 import ActionPriorTD3

    plain = train(_config(tmp_path / "plain", "low", steps=12, n_envs=2), progress=False)
    overlapped = [_config(tmp_path / f"overlap-{i}", "low", steps=12, n_envs=2, overlap=True) for i in range(2)]
    runs = [train(config, progress=False) for config in overlapped]
    manifests = [json.loads(r.manifest.read_text()) for r in (plain, *runs)]
    assert [m["hyperparameters"]["overlap"] for m in manifests] == [False, True, True]
    models = [ActionPriorTD3.load(r.model, device="cpu") for r in (plain, *runs)]
    # the same gradient steps (the last phase's too, run before learn() returns), none left over
    assert models[0]._n_updates == models[1]._n_updates == models[2]._n_updates > 0
    assert manifests[1]["throughput"]["train_s"] > 0
    # the evaluation at the last step saw the model before its last held-back updates: the final one is evaluated
    # again, so the manifest's evaluation is the saved model's
    from trajslam_bench.training.callbacks import held_out_seeds
    from trajslam_bench.training.evaluation import evaluate_policy

    steps = [row["step"] for row in csv.DictReader((runs[0].out / "eval.csv").open())]
    assert steps[-2:] == ["12", "12"] and [row["step"] for row in
                                           csv.DictReader((plain.out / "eval.csv").open())][-1:] == ["12"]
    from trajslam_bench.training.envs import level_env

    config = overlapped[0]
    again = evaluate_policy(models[1], level_env("low", config.env_options()),
                            held_out_seeds(config.eval_seed, config.eval_episodes, exclude=(config.seed,)))
    assert again["return"] == pytest.approx(manifests[1]["eval"]["return"], rel=1e-6)
    # deterministic, and not the plain run's numbers (each action comes from an older policy)
    weights = [m.policy.state_dict() for m in models]
    assert all(th.equal(weights[1][k], weights[2][k]) for k in weights[1])
    assert not all(th.equal(weights[0][k], weights[1][k]) for k in weights[0])

    # the held-back updates run between sending the actions and collecting the results
    order = []
    venv = make_vec_env("low", {"scenario": "landmarks-15", "n_trajectories": 2}, 1, 1, subprocess=True)
    assert isinstance(venv, SubprocVecEnv)
    wrapped = OverlappedVecEnv(venv, hook=lambda: order.append(("hook", venv.waiting)))
    try:
        wrapped.reset()
        wrapped.step(np.zeros((1, 3), np.float32))
    finally:
        wrapped.close()
    assert order == [("hook", True)]  # the environment's process was stepping while the hook ran


def test_training_plays_the_seed_sequence_and_evaluates_on_held_out_episodes():
    env = EpisodeSequence(LowLevelEnv("landmarks-15", n_trajectories=1), seed=1, start=1, stride=2)
    seeds = []
    for _ in range(3):
        _, info = env.reset(seed=999)  # the sequence decides, not the caller
        seeds.append(info["episode_seed"])
    assert seeds == [episode_seed(1, k) for k in (1, 3, 5)]
    held = held_out_seeds(7, 30)
    assert not set(held) & {12, 1111, 98, 4321, 123}
    with pytest.raises(ValueError, match="test seeds"):
        TrainConfig("low", "wall-1", 10, "x", eval_seed=12)
    with pytest.raises(ValueError, match="worker"):
        make_vec_env("low", {"scenario": "landmarks-15"}, 1, 2, first_episode=[0, 0], subprocess=False)


def test_every_training_setting_is_a_train_option_and_a_run_s_command_parses_back_to_it():
    from dataclasses import fields

    base = TrainConfig("high", "wall-1", 123, "out/x")
    cfg = TrainConfig("high", "wall-1", 123, "out/x", seed=3, name="n", partner="random", reward="explored",
                      reward_weights={"explored": 2.5}, collision_penalty=-5.0, obstacle_scale=0.07, n_envs=3,
                      batch_size=16, gamma=0.9, tau=0.01, learning_rate=0.001, learning_starts_episodes=2,
                      policy_noise=0.3, noise_clip=0.4, policy_delay=3, action_noise=0.2, action_prior=0.5,
                      action_prior_steps=40, prior_action=(0.1, -0.123456789), train_freq=2, gradient_steps=3, buffer_size=1000,
                      features_dim=32, net_arch=(32, 16), critic_encoder=False, overlap=True, grid_pool=2, high_action="goal",
                      eval_every=10,
                      eval_episodes=2,
                      eval_seed=8, checkpoint_every=20, keep_models=True, torch_threads=2, max_minutes=1.5,
                      env_kwargs={"n_trajectories": 4, "trajectory": "cubic", "known_correspondence": True})
    required = {"level", "scenario", "steps", "out"}
    # every setting with a default is changed here, so each one's option is exercised
    assert set(base.differences(cfg, ignore=())) == {f.name for f in fields(TrainConfig)} - required
    args = build_parser().parse_args(shlex.split(cfg.command())[1:])
    assert config_from_args(args).differences(cfg, ignore=()) == {}
    assert args.resume is False and args.seeds is None
    # a time-limited run's command names the steps it reached, keeps its buffer and drops the limit
    again = config_from_args(build_parser().parse_args(shlex.split(base.command(steps=50))[1:]))
    assert (again.steps, again.buffer_size, again.max_minutes) == (50, 123, None)


def test_train_help_documents_each_option_with_the_config_s_default(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    default = TrainConfig("low", "wall-1", 1, "x")
    for flag, value in (("--batch-size", default.batch_size), ("--lr", default.learning_rate),
                        ("--eval-seed", default.eval_seed), ("--net-arch", "128,128")):
        assert flag in text
        assert f"default {value:g})" in text if isinstance(value, float) else f"default {value})" in text
    for flag in ("--steps", "--out", "--reward-weight", "--env-option", "--separate-extractors", "--threads",
                 "--resume", "--seeds", "--backend", "--ray-address", "--quiet"):
        assert flag in text, flag


def test_bad_training_options_are_refused_with_the_reason():
    with pytest.raises(ValueError, match="high-level term"):
        TrainConfig("low", "wall-1", 10, "x", reward="c2+explored")
    with pytest.raises(ValueError, match="does not have"):
        TrainConfig("low", "wall-1", 10, "x", reward="c2", reward_weights={"rmse": 2})
    with pytest.raises(ValueError, match="level"):
        TrainConfig("middle", "wall-1", 10, "x")
    with pytest.raises(ValueError, match="grid_pool must be 1 or 2"):
        TrainConfig("high", "wall-1", 10, "x", grid_pool=4)
    with pytest.raises(ValueError, match="no grid"):
        TrainConfig("low", "wall-1", 10, "x", grid_pool=2)


def test_environments_register_their_horizon():
    assert gym.spec("trajslam_bench/LowLevel-v0").max_episode_steps == trajslam_bench.MAX_EPISODE_STEPS
    assert gym.spec("trajslam_bench/HighLevel-v0").max_episode_steps == trajslam_bench.MAX_EPISODE_STEPS


def test_the_zoo_hyperparameters_cover_both_environments_with_the_suite_policy():
    yaml = pytest.importorskip("yaml")

    conf = yaml.safe_load((ROOT / "trajslam_bench" / "training" / "hyperparams" / "td3.yml").read_text())
    from trajslam_bench.agents.td3_policy import SharedEncoderTD3Policy

    for env_id, cls in (("trajslam_bench/LowLevel-v0", LowLevelEnv), ("trajslam_bench/HighLevel-v0", HighLevelEnv)):
        hp = conf[env_id]
        assert hp["policy"] == "trajslam_bench.agents.td3_policy.SharedEncoderTD3Policy"
        assert hp["normalize"] is False and hp["batch_size"] == 256 and hp["learning_rate"] == pytest.approx(4.375e-4)
        model = TD3(SharedEncoderTD3Policy, cls(n_trajectories=1), policy_kwargs=eval(hp["policy_kwargs"]), buffer_size=10)
        assert model.policy.observation_space["state"].shape == (99,)


def test_the_zoo_hyperparameters_are_a_packaged_resource():
    from trajslam_bench.zoo import hyperparams_path, load_hyperparams

    path = hyperparams_path()
    assert path.is_absolute() and path.name == "td3.yml" and path.is_file()
    assert path.read_text() == (ROOT / "trajslam_bench" / "training" / "hyperparams" / "td3.yml").read_text()
    assert set(load_hyperparams()) == {"trajslam_bench/LowLevel-v0", "trajslam_bench/HighLevel-v0"}
    import trajslam_bench.zoo as zoo

    assert zoo.hyperparams == load_hyperparams()  # what the zoo's --conf-file trajslam_bench.zoo reads
    with pytest.raises(FileNotFoundError, match="sac"):
        hyperparams_path("sac")


@pytest.mark.slow
def test_rl_zoo_train_enjoy_and_record_video_run_from_any_folder(tmp_path):
    """The README's zoo commands, run from a folder that is not the checkout."""
    pytest.importorskip("rl_zoo3")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    conf = subprocess.run([sys.executable, "-m", "trajslam_bench.cli", "zoo-hyperparams"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=60)
    assert conf.returncode == 0 and Path(conf.stdout.strip()).is_file(), conf.stderr
    env_id = "trajslam_bench/LowLevel-v0"
    kwargs = "env_kwargs:dict(scenario='landmarks-15', n_trajectories=2)"
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "td3", "--env", env_id, "--gym-packages",
           "trajslam_bench", "--conf-file", "trajslam_bench.zoo", "-n", "20", "--eval-freq", "-1",
           "-params", "learning_starts:2", "batch_size:4", "n_envs:1", kwargs]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "logs" / "td3" / (env_id.replace("/", "-") + "_1")
    assert (run / (env_id.replace("/", "-") + ".zip")).is_file(), proc.stdout[-2000:]
    # enjoy and record_video through trajslam_bench.zoo: the zoo's own record_video has no --gym-packages
    for script, extra in (("enjoy", ["--no-render", "-n", "3"]), ("record_video", ["-n", "3"])):
        proc = subprocess.run([sys.executable, "-m", "trajslam_bench.zoo", script, "--algo", "td3", "--env", env_id,
                               "-f", "logs", *extra], cwd=tmp_path, env=env, capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, (script, proc.stderr[-3000:])
    videos = list((run / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000

def test_gradient_steps_default_to_one_per_decision_whatever_the_number_of_environments():
    assert TrainConfig("low", "wall-1", 10, "x", n_envs=1).gradient_steps_per_phase == 1
    assert TrainConfig("low", "wall-1", 10, "x", n_envs=2).gradient_steps_per_phase == 2
    assert TrainConfig("low", "wall-1", 10, "x", n_envs=2, train_freq=3).gradient_steps_per_phase == 6
    explicit = TrainConfig("low", "wall-1", 10, "x", n_envs=2, gradient_steps=1)
    assert explicit.gradient_steps_per_phase == 1 and explicit.hyperparameters()["gradient_steps"] == 1
    # a checkpoint that wrote the number the old default meant resumes under the new default
    old = TrainConfig.from_dict({**TrainConfig("low", "wall-1", 10, "x", n_envs=1).as_dict(), "gradient_steps": 1})
    assert old.differences(TrainConfig("low", "wall-1", 10, "x", n_envs=1)) == {}
    assert old.differences(TrainConfig("low", "wall-1", 10, "x", n_envs=2)) != {}
