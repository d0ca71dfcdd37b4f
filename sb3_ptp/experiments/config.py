"""Experiment and method files (YAML, in the rl-baselines3-zoo style) read into checked
dataclasses: every name and every hyperparameter is validated here, before any run."""

from __future__ import annotations

import inspect
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import yaml

from sb3_ptp import PlanningWrapper
from sb3_ptp.experiments.registry import ENVS, EVALUATIONS, METHODS

CONFIG_DIR = Path(__file__).parent / "configs"
EXPERIMENT_KEYS = frozenset(
    {"description", "envs", "seeds", "budget", "eval_steps", "episodes", "planner", "learners"}
)
LEARNER_KEYS = frozenset({"method", "evaluations", "hyperparams"})
NAME = re.compile(r"[A-Za-z0-9_.-]+")  # learner names are directory names
#: PlanningWrapper arguments a ``planner`` entry may not set (the runner or the
#: evaluation's name does).
PLANNER_RESERVED = frozenset({"self", "model", "seed", "is_valid"})


class ConfigError(ValueError):
    """A bad experiment or method file, or a grid that cannot run: raised before any run."""


class _Loader(yaml.SafeLoader):
    """YAML 1.1 reads ``1e-3`` as text; this loader reads it as the float people mean."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$"),
    list("-+0123456789."),
)


def read_yaml(path: Path) -> dict[str, Any]:
    """A YAML file holding a mapping."""
    data = yaml.load(path.read_text(), Loader=_Loader)  # noqa: S506 (a SafeLoader)
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a mapping, got {type(data).__name__}")
    return data


def _unknown(kind: str, names: Any, known: Any, where: str) -> None:
    unknown = sorted(set(names) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown {kind} {unknown}; choose from {sorted(known)}")


def method_hyperparams(method: str, env_id: str) -> dict[str, Any]:
    """The learner's constructor arguments for ``env_id``: the method file's ``default``
    entry updated by its ``env_id`` entry (rl-baselines3-zoo style, one level deep)."""
    _unknown("method", [method], METHODS, "method")
    path = CONFIG_DIR / "methods" / f"{method}.yml"
    entries = read_yaml(path)
    _unknown("env id", [key for key in entries if key != "default"], ENVS, str(path))
    hyperparams = {**(entries.get("default") or {}), **(entries.get(env_id) or {})}
    check_hyperparams(method, hyperparams, str(path))
    return hyperparams


def check_hyperparams(method: str, hyperparams: dict[str, Any], where: str) -> None:
    """Every key is a keyword argument of the method's constructor."""
    accepted = METHODS[method].accepted()
    unknown = sorted(set(hyperparams) - accepted)
    if unknown:
        raise ConfigError(
            f"{where}: {method} does not take {unknown} (its constructor takes {sorted(accepted)})"
        )


@dataclass(frozen=True)
class LearnerConfig:
    """One learner of an experiment: what it is and which evaluations share its models.

    :param method: a key of :data:`~sb3_ptp.experiments.registry.METHODS`
    :param evaluations: keys of :data:`~sb3_ptp.experiments.registry.EVALUATIONS`
    :param hyperparams: overrides of the method file's entries
    """

    method: str
    evaluations: tuple[str, ...]
    hyperparams: dict[str, Any]


@dataclass(frozen=True)
class RunSpec:
    """One run: a learner of an experiment on one env with one seed (picklable, and a
    plain dict through :func:`dataclasses.asdict` for Ray's ``param_space``)."""

    experiment: str
    learner: str
    method: str
    env_id: str
    seed: int
    hyperparams: dict[str, Any]
    evaluations: tuple[str, ...]
    eval_steps: tuple[int, ...]
    episodes: int
    planner: dict[str, Any]
    root: str

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunSpec:
        """The spec of :func:`dataclasses.asdict` output that went through JSON or Ray."""
        sequences = {key: tuple(data[key]) for key in ("evaluations", "eval_steps")}
        return cls(**{**data, **sequences})

    @property
    def run_dir(self) -> Path:
        """``<root>/<experiment>/<learner>/<env>/seed<k>``."""
        env = self.env_id.replace("/", "_")
        return Path(self.root) / self.experiment / self.learner / env / f"seed{self.seed}"

    @property
    def name(self) -> str:
        return f"{self.learner}/{self.env_id}/seed{self.seed}"

    def fingerprint(self) -> dict[str, Any]:
        """What a checkpoint of this run depends on; the evaluation points are left out,
        so that a grid can be extended to a larger budget."""
        data = asdict(self)
        for key in ("eval_steps", "root"):
            data.pop(key)
        data["evaluations"] = list(self.evaluations)
        return data


@dataclass(frozen=True)
class Experiment:
    """A named grid of learners x envs x seeds with its budget and evaluation points."""

    name: str
    envs: tuple[str, ...]
    seeds: tuple[int, ...]
    budget: int
    eval_steps: tuple[int, ...]
    episodes: int
    planner: dict[str, Any]
    learners: dict[str, LearnerConfig]

    def runs(
        self,
        root: str | Path,
        learners: list[str] | None = None,
        envs: list[str] | None = None,
        seeds: list[int] | None = None,
    ) -> list[RunSpec]:
        """The runs of the grid (or of the chosen part of it), each with its resolved
        hyperparameters."""
        _unknown("learner", learners or [], self.learners, self.name)
        _unknown("env", envs or [], self.envs, self.name)
        _unknown("seed", seeds or [], self.seeds, self.name)
        root = str(Path(root).resolve())
        specs = []
        for learner in learners or self.learners:
            config = self.learners[learner]
            for env_id in envs or self.envs:
                hyperparams = {**method_hyperparams(config.method, env_id), **config.hyperparams}
                for seed in seeds or self.seeds:
                    specs.append(
                        RunSpec(
                            self.name,
                            learner,
                            config.method,
                            env_id,
                            seed,
                            hyperparams,
                            config.evaluations,
                            self.eval_steps,
                            self.episodes,
                            self.planner,
                            root,
                        )
                    )
        return specs


def experiment_path(name: str | Path) -> Path:
    """A YAML file given by path, or the packaged ``configs/experiments/<name>.yml``."""
    path = Path(name)
    if path.suffix in (".yml", ".yaml") and path.exists():
        return path
    packaged = CONFIG_DIR / "experiments" / f"{name}.yml"
    if not packaged.exists():
        known = sorted(p.stem for p in (CONFIG_DIR / "experiments").glob("*.yml"))
        raise ConfigError(f"unknown experiment {str(name)!r}; choose from {known} or a .yml path")
    return packaged


def _int_list(data: dict[str, Any], key: str, where: str) -> tuple[int, ...]:
    values = data.get(key)
    if not isinstance(values, list) or not values or not all(type(v) is int for v in values):
        raise ConfigError(f"{where}: {key} must be a non-empty list of integers, got {values!r}")
    if len(set(values)) != len(values):
        raise ConfigError(f"{where}: {key} repeats values: {values}")
    return tuple(values)


def _learner(name: str, data: Any, envs: tuple[str, ...], where: str) -> LearnerConfig:
    where = f"{where}, learner {name!r}"
    if not isinstance(name, str) or not NAME.fullmatch(name):
        raise ConfigError(f"{where}: a learner name is letters, digits, '_', '.' or '-'")
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: must be a mapping with 'method' and 'evaluations'")
    _unknown("key", data, LEARNER_KEYS, where)
    method = data.get("method")
    _unknown("method", [method], METHODS, where)
    evaluations = data.get("evaluations")
    if not isinstance(evaluations, list) or not evaluations:
        raise ConfigError(f"{where}: evaluations must be a non-empty list")
    _unknown("evaluation", evaluations, EVALUATIONS, where)
    for evaluation in evaluations:
        spec = EVALUATIONS[evaluation]
        if method not in spec.methods:
            raise ConfigError(
                f"{where}: evaluation {evaluation!r} runs on {sorted(spec.methods)} models, "
                f"not {method}"
            )
        no_check = [env for env in envs if spec.valid_only and ENVS[env].is_valid is None]
        if no_check:
            raise ConfigError(
                f"{where}: {evaluation!r} needs a validity check, {no_check} have none"
            )
    hyperparams = data.get("hyperparams") or {}
    check_hyperparams(method, hyperparams, where)
    return LearnerConfig(method, tuple(evaluations), hyperparams)


def load_experiment(name: str | Path) -> Experiment:
    """Read and check an experiment file (see ``docs/experiments.md`` for its format).

    :raises ConfigError: naming the first problem found
    """
    path = experiment_path(name)
    data = read_yaml(path)
    where = str(path)
    _unknown("key", data, EXPERIMENT_KEYS, where)
    envs = data.get("envs")
    if not isinstance(envs, list) or not envs:
        raise ConfigError(f"{where}: envs must be a non-empty list of env ids")
    _unknown("env", envs, ENVS, where)
    seeds = _int_list(data, "seeds", where)
    eval_steps = _int_list(data, "eval_steps", where)
    budget = data.get("budget")
    if list(eval_steps) != sorted(eval_steps) or eval_steps[0] < 1 or eval_steps[-1] != budget:
        raise ConfigError(
            f"{where}: eval_steps must increase from >= 1 up to the budget ({budget}), "
            f"got {list(eval_steps)}"
        )
    episodes = data.get("episodes")
    if type(episodes) is not int or episodes < 1:
        raise ConfigError(f"{where}: episodes must be an integer >= 1, got {episodes!r}")
    planner = data.get("planner") or {}
    accepted = set(inspect.signature(PlanningWrapper.__init__).parameters) - PLANNER_RESERVED
    _unknown("planner argument", planner, accepted, where)
    learners = data.get("learners")
    if not isinstance(learners, dict) or not learners:
        raise ConfigError(f"{where}: learners must map learner names to their settings")
    return Experiment(
        name=path.stem,
        envs=tuple(envs),
        seeds=seeds,
        budget=budget,
        eval_steps=eval_steps,
        episodes=episodes,
        planner=planner,
        learners={
            name: _learner(name, settings, tuple(envs), where)
            for name, settings in learners.items()
        },
    )
