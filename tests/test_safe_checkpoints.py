"""Issue 16, item D: learned agents load without unpickling, and their weights are the manifest's."""

from __future__ import annotations

import base64
import json
import pickle
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from trajslam_bench.agents.inference import CPUIndependentActor
from trajslam_bench.agents.sb3_policy import CheckpointError, SB3Policy, load_policy, load_sb3_model
from trajslam_bench.bench import evaluate, plan
from trajslam_bench.bench.register import register_checkpoint
from trajslam_bench.registry import AgentSpec

from test_integrity import ONE

BASELINES = Path(__file__).resolve().parents[1] / "baselines"


def _observations(level: str, n: int = 6, **config) -> list[dict]:
    from trajslam_bench.envs import HighLevelEnv, LowLevelEnv

    env = (HighLevelEnv if level == "high" else LowLevelEnv)(scenario="wall-1", n_trajectories=n + 1, **config)
    obs, _ = env.reset(seed=12)
    out = [obs]
    rng = np.random.default_rng(0)
    for _ in range(n - 1):
        obs, _, done, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        out.append(obs)
        if done or trunc:
            obs, _ = env.reset(seed=98)
    space = env.observation_space
    space.seed(1)
    return out + [space.sample() for _ in range(50)]


@pytest.mark.parametrize("level", ["high", "low"])
@pytest.mark.slow
def test_shipped_agents_act_bit_identically_to_the_sb3_load(level):
    folder = BASELINES / f"td3-{level}"
    agent = SB3Policy(folder / "model.zip", folder / "manifest.json")
    old = load_sb3_model(folder / "model.zip")
    assert not hasattr(agent.model, "replay_buffer")  # a bare policy, not an unpickled algorithm
    # the agent acts through a float64 copy of it, rounded; an agent on map channels draws its grid from the
    # decision context first, so here the copy is given the observation itself
    act = CPUIndependentActor(agent.model)
    for obs in _observations(level, **({"grid_view": agent.grid_view} if level == "high" else {})):
        expected, _ = old.predict(obs, deterministic=True)
        rebuilt, _ = agent.model.predict(obs, deterministic=True)
        assert np.array_equal(rebuilt, expected)  # the same policy, bit for bit
        # the same action to float32's digits (sampled observations reach far outside the real ones, hence 1e-4)
        np.testing.assert_allclose(act(obs), np.asarray(expected, dtype=float).reshape(-1), rtol=0, atol=1e-4)


class _Payload:
    """Unpickling this writes a file: what a malicious checkpoint would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def _poisoned(src: Path, dst: Path, marker: Path, where: str = "observation_space", module: str | None = None) -> Path:
    """A copy of an SB3 zip whose pickled ``data`` entry ``where`` runs code when unpickled.

    ``module``: also say the policy class comes from that module (a class of the file's own).
    """
    with zipfile.ZipFile(src) as zin:
        entries = {n: zin.read(n) for n in zin.namelist()}
    data = json.loads(entries["data"])
    data[where][":serialized:"] = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    if module is not None:
        data["policy_class"]["__module__"] = module
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(dst, "w") as zout:
        for name, body in entries.items():
            zout.writestr(name, body)
    return dst


@pytest.fixture(scope="module")
def tiny_low(tmp_path_factory) -> Path:
    from stable_baselines3 import TD3

    from trajslam_bench.envs import LowLevelEnv

    path = tmp_path_factory.mktemp("tiny") / "low.zip"
    TD3("MultiInputPolicy", LowLevelEnv(scenario="wall-1", n_trajectories=2), learning_starts=0, buffer_size=10,
        policy_kwargs={"net_arch": [8]}, seed=0, device="cpu").save(path)
    return path


def test_a_poisoned_checkpoint_never_runs_its_payload(tmp_path, tiny_low):
    marker = tmp_path / "payload-ran"
    bad = _poisoned(tiny_low, tmp_path / "bad.zip", marker)
    policy = load_policy(bad, "low")
    obs = _observations("low", 1)[0]
    assert np.array_equal(policy.predict(obs, deterministic=True)[0],
                          load_policy(tiny_low, "low").predict(obs, deterministic=True)[0])
    # register refuses the wrong level from the plain JSON, before anything is loaded
    with pytest.raises(CheckpointError, match="it is a low-level model"):
        register_checkpoint("bad", "high", bad, out=tmp_path / "baselines")
    manifest = register_checkpoint("bad", "low", bad, out=tmp_path / "baselines")
    data = json.loads(manifest.read_text())
    assert data["policy"]["class"] == "stable_baselines3.td3.policies:MultiInputPolicy"
    agent = SB3Policy(manifest.parent / "model.zip", manifest)
    assert agent.act(obs).shape == (3,)
    assert not marker.exists()


def test_a_checkpoint_that_needs_unpickling_is_refused_unless_trusted(tmp_path, tiny_low):
    marker = tmp_path / "payload-ran"
    bad = _poisoned(tiny_low, tmp_path / "bad.zip", marker, where="policy_class", module="evil_policies")
    with pytest.raises(CheckpointError, match="policy class evil_policies:MultiInputPolicy is not one.*--trust-pickle"):
        SB3Policy(bad, level="low")
    with pytest.raises(CheckpointError, match="--trust-pickle"):
        register_checkpoint("bad", "low", bad, out=tmp_path / "baselines")
    assert not marker.exists() and not (tmp_path / "baselines").exists()
    with pytest.warns(RuntimeWarning, match="unpickling it as trusted"):
        with pytest.raises(CheckpointError):  # the trusted load runs the payload (which breaks the model)
            SB3Policy(bad, level="low", trust_pickle=True)
    assert marker.exists()


@pytest.mark.slow
def test_weights_that_are_not_the_manifests_are_refused(tmp_path, tiny_low):
    folder = tmp_path / "td3-low"
    folder.mkdir()
    manifest = json.loads((BASELINES / "td3-low" / "manifest.json").read_text())
    (folder / "manifest.json").write_text(json.dumps(manifest))
    shutil.copyfile(tiny_low, folder / "model.zip")  # swapped weights, manifest left as it was
    with pytest.raises(CheckpointError, match=f"SHA-256 is [0-9a-f]{{64}}, the manifest says {manifest['sha256']}"):
        SB3Policy(folder / "model.zip", folder / "manifest.json")
    spec = AgentSpec("swapped", "low", SB3Policy, learned=True,
                     kwargs={"weights": str(folder / "model.zip"), "manifest": str(folder / "manifest.json")})
    records = evaluate(plan([ONE], [spec]), None, workers=1, progress=False)
    assert all(r.status == "failed" and "could not be built" in r.error and "SHA-256" in r.error for r in records)


def test_resume_unpickles_only_its_own_run_folder(tmp_path):
    from trajslam_bench.training.train import CHECKPOINTS, LATEST, TrainingError, latest_checkpoint

    elsewhere = tmp_path / "given" / "step-1"
    elsewhere.mkdir(parents=True)
    for name in ("model.zip", "replay_buffer.pkl"):
        (elsewhere / name).write_bytes(b"x")
    index = tmp_path / "run" / CHECKPOINTS / LATEST
    index.parent.mkdir(parents=True)
    index.write_text(json.dumps({"dir": "../../given/step-1"}))
    with pytest.raises(TrainingError, match="outside this run's"):
        latest_checkpoint(tmp_path / "run")
    own = index.parent / "step-1"
    shutil.copytree(elsewhere, own)
    index.write_text(json.dumps({"dir": "step-1"}))
    assert Path(latest_checkpoint(tmp_path / "run")["_folder"]) == own


SIDE_EFFECTS = """
from pathlib import Path

Path({marker!r}).write_text("imported")


def Policy(**kwargs):
    raise RuntimeError("built")
"""


def _manifest_naming(tmp_path, monkeypatch, factory: str):
    """The learned baseline a folder on ``$TRAJSLAM_BENCH_BASELINES`` declares, its manifest naming ``factory``."""
    from trajslam_bench.registry import BASELINES_ENV, _baseline_specs

    folder = tmp_path / "baselines" / "named"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "model.zip").write_bytes(b"not a checkpoint")
    (folder / "manifest.json").write_text(json.dumps({"name": "named-factory", "level": "low", "weights": "model.zip",
                                                      "factory": factory}))
    monkeypatch.setenv(BASELINES_ENV, str(tmp_path / "baselines"))
    (spec,) = [s for s in _baseline_specs() if s.name == "named-factory"]
    return spec


@pytest.mark.parametrize("factory", ["os:system", "side_effects:Policy"])
def test_a_manifest_naming_code_outside_the_policy_builders_is_refused(tmp_path, monkeypatch, factory):
    from trajslam_bench.registry import LEARNED_FACTORIES, RegistryError

    marker = tmp_path / "imported"
    (tmp_path / "side_effects.py").write_text(SIDE_EFFECTS.format(marker=str(marker)))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("TRAJSLAM_BENCH_TRUST_PICKLE", raising=False)
    spec = _manifest_naming(tmp_path, monkeypatch, factory)
    assert spec.factory == factory and spec.learned
    with pytest.raises(RegistryError, match=f"names the factory '{factory}', which is not one of the suite's policy "
                                            f"builders \\({LEARNED_FACTORIES[0]}\\).*--trust-pickle"):
        spec.build()
    assert not marker.exists() and "side_effects" not in sys.modules
    # trusted, it is imported (and its module's code runs), with a warning
    monkeypatch.setenv("TRAJSLAM_BENCH_TRUST_PICKLE", "1")
    with pytest.warns(RuntimeWarning, match="as trusted"):
        assert spec.resolve() is not None
    assert marker.exists() == (factory == "side_effects:Policy")
    sys.modules.pop("side_effects", None)


@pytest.mark.slow
def test_a_scoring_run_records_the_refused_factory_and_the_default_one_still_loads(tmp_path, monkeypatch):
    from trajslam_bench.registry import DEFAULT_LEARNED_FACTORY

    marker = tmp_path / "imported"
    (tmp_path / "side_effects.py").write_text(SIDE_EFFECTS.format(marker=str(marker)))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delenv("TRAJSLAM_BENCH_TRUST_PICKLE", raising=False)
    spec = _manifest_naming(tmp_path, monkeypatch, "side_effects:Policy")
    records = evaluate(plan([ONE], [spec]), None, workers=1, progress=False)
    assert records and all(r.status == "failed" and "could not be built" in r.error
                           and "not one of the suite's policy builders" in r.error for r in records)
    assert not marker.exists()
    # the suite's own baselines name the default builder, or none (which means it)
    for folder in ("td3-high", "td3-low"):
        manifest = json.loads((BASELINES / folder / "manifest.json").read_text())
        assert manifest.get("factory", DEFAULT_LEARNED_FACTORY) == DEFAULT_LEARNED_FACTORY
