"""The agent registry: every agent the suite can build, by level and name, with its metadata.

Agents come in four ways, all listed by ``trajslam-bench agents``:

1. **Built-in baselines** (the table below): ``random``, ``nearest-landmark`` and
   ``frontier`` at the high level; ``random``, ``shortest-path`` and
   ``greedy-uncertainty`` at the low level. ``fixed`` (the scenario's prescribed sensing
   locations) is a high-level partner only, never scored itself.
2. **User code**: ``register_agent("low", "mine", MyAgent)``, or the decorator
   ``@register_agent("low", "mine", description=...)`` on an :class:`~trajslam_bench.contract.Agent`
   subclass or a factory function.
3. **Plugins**: a separately installed package declares an entry point in the group
   ``trajslam_bench.agents`` (``[project.entry-points."trajslam_bench.agents"]``, ``mine =
   "my_pkg:MyAgent"``). The object it names is an :class:`AgentSpec`, a list of them, an
   ``Agent`` subclass (its ``name``, ``level``, ``description`` and ``privileged`` class
   attributes are the metadata), or a function returning any of those. A plugin that
   fails to load gives a warning naming its distribution; the others still load.
4. **Learned baselines**: a folder under ``baselines/`` with a ``manifest.json`` (written
   by ``trajslam-bench register`` or the training command) and its weights; the suite's
   ``baselines/``, ``./baselines`` of the working directory and ``$TRAJSLAM_BENCH_BASELINES``
   are searched (:func:`baseline_dirs`).

Each :class:`AgentSpec` says what the leaderboard must say about the agent: whether it reads
privileged ground truth (only then does the loop hand it ``context.truth``) and whether it is
learned (then its weights' hash is its version). A name is taken once per level: registering
it again raises unless ``overwrite=True`` (a warning), and a built-in agent is never replaced.
Building an agent imports its module only then, so listing agents is cheap.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import json
import os
import warnings
from dataclasses import dataclass, field, replace
from importlib import metadata
from pathlib import Path
from typing import Any, cast
from collections.abc import Callable, Iterable, Mapping

from trajslam_bench.contract import LEVELS, PRESCRIBED, Agent, Level

__all__ = ["AgentSpec", "RegistryError", "register_agent", "agent_spec", "agent_specs", "agent_names", "make_agent",
           "ENTRY_POINT_GROUP", "baseline_dirs", "baseline_spec", "load_baseline_manifest", "LEARNED_FACTORIES",
           "DEFAULT_LEARNED_FACTORY"]

ENTRY_POINT_GROUP = "trajslam_bench.agents"

DEFAULT_LEARNED_FACTORY = "trajslam_bench.agents.sb3_policy:SB3Policy"
"""What builds a learned baseline whose manifest names no ``factory``."""

LEARNED_FACTORIES = (DEFAULT_LEARNED_FACTORY,)
"""The suite's own policy builders: the only ``factory`` a baseline manifest may name.

A manifest is data that came with a checkpoint; importing the ``module:attribute`` it names
would run that module's code. Another factory is refused when the agent is built unless
the user trusts the checkpoint's origin (``--trust-pickle`` or
``TRAJSLAM_BENCH_TRUST_PICKLE=1``, the flag that lets checkpoints be unpickled)."""
BASELINES_ENV = "TRAJSLAM_BENCH_BASELINES"
"""Environment variable: extra folders (``os.pathsep``-separated) searched for learned baselines."""


class RegistryError(KeyError, ValueError):
    """An unknown agent, two agents under one name, or a malformed agent declaration."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


@dataclass(frozen=True)
class AgentSpec:
    """What the suite knows about one agent.

    Attributes:
        name: the name it is loaded by (unique per level).
        level: ``"high"`` (sensing locations) or ``"low"`` (trajectories).
        factory: an ``Agent`` subclass, a function ``(**kwargs) -> Agent``, or the import
            path ``"package.module:attribute"`` of one (imported when first built).
        description: one line for listings and the leaderboard.
        privileged: reads ground truth no real robot has (the leaderboard marks it).
        learned: trained weights (``weights`` and a ``manifest``).
        weights: path of the weights file of a learned agent.
        manifest: the training manifest of a learned agent (config, seed, steps, commit,
            scores, observation-layout fingerprint).
        version: version string; for learned agents the weights' SHA-256 prefix.
        source: ``"built-in"``, ``"user"``, ``"plugin <distribution>"`` or ``"baseline <folder>"``.
        kwargs: keyword arguments passed to the factory.
        partner_only: plays only as a track's partner, never as the agent under test
            (the leaderboard does not score it): ``fixed``, which has nothing to choose.
    """

    name: str
    level: Level
    factory: Callable[..., Agent] | str
    description: str = ""
    privileged: bool = False
    learned: bool = False
    weights: str | None = None
    manifest: Mapping[str, Any] | None = field(default=None, repr=False)
    version: str = "1"
    source: str = "user"
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    partner_only: bool = False

    def __post_init__(self) -> None:
        if self.level not in LEVELS:
            raise RegistryError(f"agent {self.name!r}: level must be 'high' or 'low', got {self.level!r}")
        if not isinstance(self.name, str) or not self.name or any(c.isspace() for c in self.name):
            raise RegistryError(f"agent names are non-empty strings without spaces, got {self.name!r}")

    def resolve(self) -> Callable[..., Agent]:
        """The factory itself (imports it when it is given by path).

        Raises:
            RegistryError: it cannot be imported, or a baseline manifest names a factory
                outside :data:`LEARNED_FACTORIES` and the user does not trust the checkpoint.
        """
        if not isinstance(self.factory, str):
            return self.factory
        if self.learned and self.source.startswith("baseline ") and self.factory not in LEARNED_FACTORIES:
            self._trusted_factory()
        module, _, attr = self.factory.partition(":")
        try:
            obj: Any = importlib.import_module(module)
            for part in attr.split("."):
                obj = getattr(obj, part)
        except (ImportError, AttributeError) as exc:
            raise RegistryError(f"{self.level}-level agent {self.name!r}: cannot import {self.factory!r}: "
                                f"{exc}") from exc
        return obj

    def build(self, **kwargs: Any) -> Agent:
        """A fresh agent (``kwargs`` override the spec's own)."""
        agent = self.resolve()(**{**self.kwargs, **kwargs})
        if not isinstance(agent, Agent):
            raise RegistryError(f"{self.level}-level agent {self.name!r}: its factory returned "
                                f"{type(agent).__name__}, not an Agent")
        if agent.level != self.level:
            raise RegistryError(f"agent {self.name!r} is registered at the {self.level} level but builds a "
                                f"{agent.level}-level agent")
        agent.name = self.name
        agent.privileged = self.privileged  # the declaration the leaderboard marks decides what it is shown
        return agent

    def _trusted_factory(self) -> None:
        from trajslam_bench.agents.sb3_policy import TRUST_PICKLE_ENV, trust_pickle_default

        where = (self.manifest or {}).get("_path") or self.kwargs.get("manifest") or self.source
        if not trust_pickle_default():
            raise RegistryError(
                f"{self.level}-level agent {self.name!r}: its manifest {where} names the factory {self.factory!r}, "
                f"which is not one of the suite's policy builders ({', '.join(LEARNED_FACTORIES)}); importing it "
                f"would run its code: load it only if you trust where it came from: --trust-pickle "
                f"(or {TRUST_PICKLE_ENV}=1)")
        warnings.warn(f"{where}: importing the factory {self.factory!r} it names as trusted (it can run code)",
                      RuntimeWarning, stacklevel=4)

    def as_dict(self) -> dict:
        """JSON-ready metadata (for listings and run manifests)."""
        return {"name": self.name, "level": self.level, "description": self.description,
                "privileged": self.privileged, "learned": self.learned, "version": self.version,
                "source": self.source, "weights": self.weights,
                "factory": self.factory if isinstance(self.factory, str) else _qualname(self.factory)}


def _qualname(obj) -> str:
    return f"{getattr(obj, '__module__', '?')}:{getattr(obj, '__qualname__', repr(obj))}"


_BUILTINS = (
    AgentSpec("random", "high", "trajslam_bench.agents.high_level:RandomSensing",
              "uniform random sensing locations (the thesis's coverage baseline)", source="built-in"),
    AgentSpec("nearest-landmark", "high", "trajslam_bench.agents.high_level:NearestLandmark",
              "towards the nearest undiscovered landmark (thesis 5.2.3); reads the true landmarks",
              privileged=True, source="built-in"),
    AgentSpec("frontier", "high", "trajslam_bench.agents.high_level:FrontierExploration",
              "frontier exploration (Yamauchi 1997, explore_lite ranking) over planned free-space paths",
              source="built-in"),
    AgentSpec(PRESCRIBED, "high", "trajslam_bench.agents.high_level:PrescribedSensing",
              "the scenario's prescribed sensing locations, in order (a partner where a scenario has them)",
              source="built-in", partner_only=True),
    AgentSpec("random", "low", "trajslam_bench.agents.low_level:RandomTrajectory",
              "uniform random Bezier parameters (the thesis's RMSE baseline)", source="built-in"),
    AgentSpec("shortest-path", "low", "trajslam_bench.agents.low_level:ShortestPath",
              "the straight line to the sensing location", source="built-in"),
    AgentSpec("greedy-uncertainty", "low", "trajslam_bench.agents.low_level:GreedyUncertainty",
              "Kollar & Roy 2008: simulate the filter along candidate curves, keep the least uncertain",
              source="built-in"),
)

_SPECS: dict[tuple[str, str], AgentSpec] = {}
_loaded = False


def _add(spec: AgentSpec, overwrite: bool = False) -> None:
    key = (spec.level, spec.name)
    old = _SPECS.get(key)
    if old is not None and old.source == "built-in" and spec.source != "built-in":
        # a plugin importing register_agent(..., overwrite=True) must not pass itself off as a baseline
        raise RegistryError(f"two {spec.level}-level agents named {spec.name!r}: one from {old.source}, one from "
                            f"{spec.source}; a built-in agent cannot be replaced (not even with overwrite=True): "
                            f"rename yours")
    if old is not None and not overwrite:
        raise RegistryError(f"two {spec.level}-level agents named {spec.name!r}: one from {old.source}, one from "
                            f"{spec.source}; rename one (or pass overwrite=True)")
    if old is not None:
        warnings.warn(f"trajslam-bench: the {spec.level}-level agent {spec.name!r} from {old.source} was replaced by "
                      f"one from {spec.source}", RuntimeWarning, stacklevel=4)
    _SPECS[key] = spec


def register_agent(level: Level, name: str, factory: Callable[..., Agent] | str | None = None, *,
                   description: str = "", privileged: bool = False, learned: bool = False,
                   weights: str | None = None, manifest: Mapping[str, Any] | None = None, version: str = "1",
                   overwrite: bool = False, **kwargs: Any):
    """Register an agent; without ``factory``, a decorator for a class or factory function.

    ``overwrite=True`` replaces a user or plugin agent of that name (with a warning); a
    built-in agent can never be replaced. The replacement is a new agent to the result
    store (its key names the agent's source), so it never inherits the old one's episodes.

    Raises:
        RegistryError: bad level or name, the name is taken at that level (and not
            ``overwrite``), or it is a built-in agent's name.
    """
    def add(obj):
        doc = description or _first_line(obj)
        _ensure_loaded()
        _add(AgentSpec(name, level, obj, doc, privileged, learned, weights, manifest, version, "user", kwargs),
             overwrite)
        return obj

    if level not in LEVELS:
        raise RegistryError(f"level must be 'high' or 'low', got {level!r}")
    return add if factory is None else add(factory)


def _first_line(obj) -> str:
    doc = inspect.getdoc(obj) if not isinstance(obj, str) else ""
    return doc.strip().splitlines()[0] if doc else ""


def agent_spec(level: Level, name: str) -> AgentSpec:
    """The spec of a registered agent.

    Raises:
        RegistryError: unknown level or name (the message lists the known names).
    """
    _ensure_loaded()
    if level not in LEVELS:
        raise RegistryError(f"level must be 'high' or 'low', got {level!r}")
    try:
        return _SPECS[(level, name)]
    except KeyError:
        raise RegistryError(f"unknown {level}-level agent {name!r}; known: {', '.join(agent_names(level))}") from None


def agent_specs(level: Level | None = None) -> list[AgentSpec]:
    """Every registered agent (of one level), built-ins first."""
    _ensure_loaded()
    return [s for s in _SPECS.values() if level is None or s.level == level]


def agent_names(level: Level) -> list[str]:
    """Registered agent names of a level."""
    return [s.name for s in agent_specs(level)]


def make_agent(level: Level, name: str | Agent, **kwargs: Any) -> Agent:
    """Build a registered agent by name (an :class:`Agent` instance passes through)."""
    if isinstance(name, Agent):
        if name.level != level:
            raise RegistryError(f"agent {name.name!r} is a {name.level}-level agent, not {level}-level")
        return name
    return agent_spec(level, name).build(**kwargs)


# ---------------------------------------------------------------------------- discovery
def _ensure_loaded() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for spec in _BUILTINS:
        _add(spec)
    for spec in _baseline_specs():
        _try_add(spec, f"baseline folder {spec.source}")
    for spec, where in _plugin_specs():
        _try_add(spec, where)


def _try_add(spec: AgentSpec, where: str) -> None:
    try:
        _add(spec)
    except RegistryError as exc:
        warnings.warn(f"trajslam-bench: skipped the agent from {where}: {exc}", RuntimeWarning, stacklevel=3)


def _specs_of(obj, source: str, entry_name: str) -> list[AgentSpec]:
    if isinstance(obj, AgentSpec):
        return [replace(obj, source=source)]
    if isinstance(obj, (list, tuple)):
        return [s for o in obj for s in _specs_of(o, source, entry_name)]
    if inspect.isclass(obj) and issubclass(obj, Agent):
        level = cast(Level, getattr(obj, "level", None))  # whatever the class says: AgentSpec checks it
        name = obj.__dict__.get("name") or entry_name
        return [AgentSpec(name, level, obj, getattr(obj, "description", "") or _first_line(obj),
                          bool(getattr(obj, "privileged", False)), source=source)]
    if callable(obj):
        return _specs_of(obj(), source, entry_name)
    raise RegistryError(f"entry point {entry_name!r} names {type(obj).__name__}, not an AgentSpec, an Agent "
                        f"subclass or a function returning them")


def _plugin_specs() -> Iterable[tuple[AgentSpec, str]]:
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        dist = getattr(ep, "dist", None)
        where = f"plugin {dist.name if dist is not None else '?'} (entry point {ep.name} = {ep.value})"
        source = f"plugin {dist.name if dist is not None else ep.value}"
        try:
            specs = _specs_of(ep.load(), source, ep.name)
        except Exception as exc:  # a broken plugin must not take the others down
            warnings.warn(f"trajslam-bench: could not load the agent plugin from {where}: "
                          f"{type(exc).__name__}: {exc}", RuntimeWarning, stacklevel=3)
            continue
        for spec in specs:
            yield spec, where


def baseline_dirs() -> list[Path]:
    """Folders searched for learned baselines, in this order.

    The suite's own ``baselines/`` (in the package, or next to it in a checkout), then
    ``./baselines`` of the working directory (where ``trajslam-bench register`` writes by
    default, so ``register NAME`` and ``run --low NAME`` in one folder agree), then each
    folder of ``$TRAJSLAM_BENCH_BASELINES`` (``os.pathsep``-separated). A folder that does not
    exist is skipped, one reached twice counts once.
    """
    here = Path(__file__).resolve().parent
    dirs = [here / "baselines", here.parent / "baselines"]
    try:
        dirs.append(Path.cwd() / "baselines")
    except OSError:  # the working directory was deleted
        pass
    dirs += [Path(p) for p in os.environ.get(BASELINES_ENV, "").split(os.pathsep) if p]
    seen, out = set(), []
    for d in dirs:
        r = d.resolve() if d.exists() else d
        if r not in seen and d.is_dir():
            seen.add(r)
            out.append(d)
    return out


def load_baseline_manifest(path: str | Path) -> dict:
    """Read and check one ``manifest.json`` of a learned baseline.

    Raises:
        RegistryError: missing, not JSON, missing keys, or weights file missing.
    """
    path = Path(path)
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise RegistryError(f"{path}: no such manifest") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise RegistryError(f"{path}: not a readable JSON manifest: {exc}") from exc
    missing = [k for k in ("name", "level", "weights") if k not in manifest]
    if missing:
        raise RegistryError(f"{path}: manifest lacks {', '.join(missing)}")
    weights = path.parent / manifest["weights"]
    if not weights.is_file():
        raise RegistryError(f"{path}: its weights file {weights} does not exist")
    manifest["_weights_path"] = str(weights)
    return manifest


def _sha(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def baseline_spec(manifest_path: str | Path) -> AgentSpec:
    """The agent a learned baseline's ``manifest.json`` describes, as the registry would list it.

    Its version is the first 12 hex digits of its weights' SHA-256, so re-scoring follows the
    weights and not the manifest's other fields.

    Raises:
        RegistryError: the manifest is not readable or its weights are missing (:func:`load_baseline_manifest`).
    """
    manifest_path = Path(manifest_path)
    m = load_baseline_manifest(manifest_path)
    weights = m["_weights_path"]
    return AgentSpec(
        m["name"], m["level"], m.get("factory", DEFAULT_LEARNED_FACTORY),
        m.get("description", f"learned {m.get('algo', '')} policy".strip()), bool(m.get("privileged", False)),
        True, weights, {k: v for k, v in m.items() if not k.startswith("_")}, _sha(Path(weights))[:12],
        f"baseline {manifest_path.parent}", {"weights": weights, "manifest": str(manifest_path)})


def _baseline_specs() -> Iterable[AgentSpec]:
    for folder in baseline_dirs():
        for manifest_path in sorted(folder.glob("*/manifest.json")):
            try:
                spec = baseline_spec(manifest_path)
            except RegistryError as exc:
                warnings.warn(f"trajslam-bench: skipped a learned baseline: {exc}", RuntimeWarning, stacklevel=3)
                continue
            yield spec
