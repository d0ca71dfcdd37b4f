"""Experiment and method files (YAML, in the rl-baselines3-zoo style) read into checked
dataclasses: every name and every hyperparameter is validated here, before any run."""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import yaml

from sb3_ptp.experiments.registry import ENVS, EVALUATIONS, METHODS
from sb3_ptp.planning import make_planner
from sb3_ptp.vae import VAEConfig

CONFIG_DIR = Path(__file__).parent / "configs"
EXPERIMENT_KEYS = frozenset(
    {
        "description",
        "envs",
        "seeds",
        "budget",
        "eval_steps",
        "episodes",
        "planner",
        "learners",
        "vae",
    }
)
LEARNER_KEYS = frozenset({"method", "evaluations", "hyperparams"})
#: The keys of a ``vae:`` training spec, the required ones first.
VAE_TRAIN_KEYS = ("samples", "epochs", "dynamics_weight", "latent_dim", "beta")
VAE_REWARDS = ("state", "latent")
NAME = re.compile(r"[A-Za-z0-9_.-]+")  # learner names are directory names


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
class VAESpec:
    """An experiment's ``vae:`` section: the VAE that encodes its images, saved (``path``)
    or trained once per experiment (``train``), and the latent goal wrapper's reward.

    :param reward: ``"state"`` (Eq. 2, the env's reward of the true states) or
        ``"latent"`` (Eq. 4, the latent distance)
    :param path: a path given to ``ConvVAE.save`` (its ``.pt`` and ``.json``)
    :param train: every key of :data:`VAE_TRAIN_KEYS`, the optional ones filled with
        ``VAEConfig``'s defaults
    """

    reward: str
    path: str | None = None
    train: dict[str, Any] | None = None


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
    #: the experiment's VAE, as :func:`sb3_ptp.experiments.latent.experiment_vae` gives it
    #: (``reward``, ``config``, ``weights_sha256``); None for state envs
    vae: dict[str, Any] | None = None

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

    @property
    def vae_path(self) -> Path:
        """``<root>/<experiment>/vae/vae``: where the experiment's VAE is saved."""
        return Path(self.root) / self.experiment / "vae" / "vae"

    def fingerprint(self) -> dict[str, Any]:
        """What a checkpoint of this run depends on; the evaluation points are left out,
        so that a grid can be extended to a larger budget (and ``vae`` for state envs, so
        that their older run directories still match)."""
        data = asdict(self)
        for key in ("eval_steps", "root"):
            data.pop(key)
        if self.vae is None:
            data.pop("vae")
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
    vae: VAESpec | None = None
    description: str = ""

    @property
    def n_runs(self) -> int:
        """Runs of the whole grid: learners x envs x seeds."""
        return len(self.learners) * len(self.envs) * len(self.seeds)

    @property
    def n_evaluation_episodes(self) -> int:
        """Evaluation episodes of the whole grid: every run's evaluations at every point."""
        evaluations = (
            sum(len(config.evaluations) for config in self.learners.values())
            * len(self.envs)
            * len(self.seeds)
        )
        return evaluations * len(self.eval_steps) * self.episodes

    def check_selection(
        self,
        learners: list[str] | None = None,
        envs: list[str] | None = None,
        seeds: list[int] | None = None,
    ) -> None:
        """:raises ConfigError: for a learner, env or seed that is not in the grid"""
        _unknown("learner", learners or [], self.learners, self.name)
        _unknown("env", envs or [], self.envs, self.name)
        _unknown("seed", seeds or [], self.seeds, self.name)

    def runs(
        self,
        root: str | Path,
        learners: list[str] | None = None,
        envs: list[str] | None = None,
        seeds: list[int] | None = None,
        vae: dict[str, Any] | None = None,
    ) -> list[RunSpec]:
        """The runs of the grid (or of the chosen part of it), each with its resolved
        hyperparameters.

        :param vae: the experiment's VAE (:func:`sb3_ptp.experiments.latent.experiment_vae`),
            which an experiment with a ``vae:`` section needs and one without may not have
        """
        self.check_selection(learners, envs, seeds)
        if (self.vae is None) != (vae is None):
            raise ConfigError(
                f"{self.name}: "
                + (
                    "has a vae: section: pass runs() its VAE "
                    "(sb3_ptp.experiments.latent.experiment_vae)"
                    if vae is None
                    else "has no vae: section, so its runs take no VAE"
                )
            )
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
                            vae,
                        )
                    )
        return specs


def packaged_experiments() -> list[str]:
    """The names of the experiments that come with the package."""
    return sorted(path.stem for path in (CONFIG_DIR / "experiments").glob("*.yml"))


def experiment_path(name: str | Path) -> Path:
    """A YAML file given by path, or the packaged ``configs/experiments/<name>.yml``."""
    path = Path(name)
    if path.suffix in (".yml", ".yaml") and path.exists():
        return path
    packaged = CONFIG_DIR / "experiments" / f"{name}.yml"
    if not packaged.exists():
        raise ConfigError(
            f"unknown experiment {str(name)!r}; choose from {packaged_experiments()} or a "
            ".yml path (python -m sb3_ptp.experiments list)"
        )
    return packaged


def _int_list(data: dict[str, Any], key: str, where: str) -> tuple[int, ...]:
    values = data.get(key)
    if not isinstance(values, list) or not values or not all(type(v) is int for v in values):
        raise ConfigError(f"{where}: {key} must be a non-empty list of integers, got {values!r}")
    if len(set(values)) != len(values):
        raise ConfigError(f"{where}: {key} repeats values: {values}")
    return tuple(values)


def _number(value: Any, integer: bool, low: float) -> bool:
    """``value`` is an int (or, unless ``integer``, a float) >= ``low``, and no bool."""
    kinds = (int,) if integer else (int, float)
    return isinstance(value, kinds) and not isinstance(value, bool) and value >= low


def _vae(data: Any, envs: list[str], where: str) -> VAESpec:
    """The checked ``vae:`` section of an experiment with the env ids ``envs``."""
    where = f"{where}, vae"
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: must be a mapping with 'path' or a training spec")
    _unknown("key", data, {"path", "reward", *VAE_TRAIN_KEYS}, where)
    reward = data.get("reward", "state")
    if reward not in VAE_REWARDS:
        raise ConfigError(f"{where}: reward must be one of {list(VAE_REWARDS)}, got {reward!r}")
    if len(envs) != 1:
        raise ConfigError(f"{where}: one VAE encodes one env's images; give one env, not {envs}")
    states = [env for env in envs if not ENVS[env].images]
    if states:
        image_ids = sorted(env for env, suite in ENVS.items() if suite.images)
        raise ConfigError(
            f"{where}: a VAE encodes image observations, but {states} is a state env id; "
            f"use an image id ({image_ids}) or drop the vae: section"
        )
    training = {key: data[key] for key in VAE_TRAIN_KEYS if key in data}
    if "path" in data:
        if training:
            raise ConfigError(
                f"{where}: give either path (a saved VAE) or a training spec, not both "
                f"(found {sorted(training)} next to path)"
            )
        if not isinstance(data["path"], str):
            raise ConfigError(f"{where}: path must be a string, got {data['path']!r}")
        return VAESpec(reward, path=data["path"])
    missing = [key for key in VAE_TRAIN_KEYS[:3] if key not in data]
    if missing:
        raise ConfigError(f"{where}: a training spec needs {missing} (or give a saved VAE's path)")
    rules = {  # key: (integer, lowest value)
        "samples": (True, 2),
        "epochs": (True, 1),
        "dynamics_weight": (False, 0),
        "latent_dim": (True, 1),
        "beta": (False, 0),
    }
    for key, value in training.items():
        integer, low = rules[key]
        if not _number(value, integer, low):
            kind = "an integer" if integer else "a number"
            raise ConfigError(f"{where}: {key} must be {kind} >= {low}, got {value!r}")
    defaults = VAEConfig()
    train = {"latent_dim": defaults.latent_dim, "beta": defaults.beta, **training}
    for key in ("dynamics_weight", "beta"):
        train[key] = float(train[key])
    return VAESpec(reward, train=train)


def _learner(
    name: str, data: Any, envs: tuple[str, ...], has_vae: bool, where: str
) -> LearnerConfig:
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
        if has_vae and method == "mpc":
            raise ConfigError(f"{where}: mpc fits the dynamics of states, not of VAE latents")
        if spec.latent_planner is not None and not has_vae:
            raise ConfigError(
                f"{where}: evaluation {evaluation!r} plans in a VAE's latent space: the "
                "experiment needs a vae: section (and an image env)"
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
    vae = None if data.get("vae") is None else _vae(data["vae"], envs, where)
    images = [env for env in envs if ENVS[env].images]
    if images and vae is None:
        raise ConfigError(
            f"{where}: {images} observe images, which need a vae: section (a saved VAE's "
            "path or a training spec; docs/experiments.md, image experiments)"
        )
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
    if not isinstance(planner, dict):
        raise ConfigError(
            f"{where}: planner must be a mapping {{name: preset, **arguments}}, got {planner!r}"
        )
    try:
        make_planner(planner)
    except (TypeError, ValueError) as error:
        raise ConfigError(f"{where}: planner: {error}") from None
    learners = data.get("learners")
    if not isinstance(learners, dict) or not learners:
        raise ConfigError(f"{where}: learners must map learner names to their settings")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{where}: description must be a string, got {description!r}")
    return Experiment(
        name=path.stem,
        description=" ".join(description.split()),
        envs=tuple(envs),
        seeds=seeds,
        budget=budget,
        eval_steps=eval_steps,
        episodes=episodes,
        planner=planner,
        learners={
            name: _learner(name, settings, tuple(envs), vae is not None, where)
            for name, settings in learners.items()
        },
        vae=vae,
    )
