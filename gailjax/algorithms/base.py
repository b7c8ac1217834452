"""What every extraction algorithm shares: its frozen config's base and fields, the beta
schedules of the DAgger family, and the :class:`Extraction` it returns.

A config is a frozen, keyword-only dataclass whose fields carry their own help, choices and
checks (:func:`setting`); ``__post_init__`` checks every field from that metadata, so a bad
value fails where the config is made, with the field's name. The CLI builds its flags from the
same fields (``gailjax.cli``), so each default lives in one place: the config.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from sklearn.tree import DecisionTreeClassifier

from gailjax import checks, trees
from gailjax import envs as envs_lib
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError, GailjaxSettingError, GailjaxTypeError
from gailjax.metrics import ReturnStats, evaluate
from gailjax.policies import Policy, check_expert_for_env
from gailjax.rollout import Dataset
from gailjax.trees import PAPER_CCP_ALPHA, TreeArrays, as_policy

# what a setting's ``check`` names: the function that validates (and normalises) its value
_CHECKS = {
    "positive": checks.check_positive_int,
    "nonnegative": checks.check_nonnegative,
    "unit": checks.check_unit_interval,
    "flag": checks.check_flag,
    "depth": checks.check_depth,
    "mixing": lambda value, name: _check_mixing(value, name),
    "seed": checks.check_seed,
    "positive_number": lambda value, name: _check_positive_number(value, name),
    "even": lambda value, name: _check_even(value, name),
}


def _check_positive_number(value, name: str) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not 0 < value < float("inf")
    ):
        raise GailjaxError(f"{name}: expected a finite number > 0, got {value!r}")
    return float(value)


def _check_even(value, name: str) -> int:
    value = checks.check_positive_int(value, name)
    if value < 2 or value % 2:
        raise GailjaxError(f"{name}: expected an even number >= 2 (antithetic pairs), got {value}")
    return value


def setting(default, help: str, *, check: str | None = None, choices=(), cli: bool = True):
    """A config field with its documentation: ``help`` (also the CLI flag's help), ``check``
    (a key of ``_CHECKS``), ``choices`` (allowed values) and ``cli`` (False: no CLI flag)."""
    meta = {"help": help, "check": check, "choices": tuple(choices), "cli": cli}
    return dataclasses.field(default=default, metadata=meta)


@dataclasses.dataclass(frozen=True, kw_only=True)
class Settings:
    """A frozen config whose fields are :func:`setting` s, each checked when it is made."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.metadata.get("choices") and value not in f.metadata["choices"]:
                raise GailjaxSettingError(
                    f.name, f"{f.name}: expected one of {f.metadata['choices']}, got {value!r}"
                )
            check = f.metadata.get("check")
            if check and not (value is None and f.default is None):
                try:
                    object.__setattr__(self, f.name, _CHECKS[check](value, f.name))
                except GailjaxError as err:
                    raise GailjaxSettingError(f.name, str(err)) from None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def build(cls, config=None, **settings):
        """``config`` (default: the defaults) with ``settings`` replaced; an unknown setting or
        a config of another algorithm is an error naming it."""
        if config is None:
            config = cls()
        elif not isinstance(config, cls):
            raise GailjaxTypeError(
                f"config: expected a {cls.__name__}, got {type(config).__name__}"
            )
        unknown = sorted(set(settings) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            known = ", ".join(f.name for f in dataclasses.fields(cls))
            raise GailjaxError(f"{cls.__name__}: unknown settings {unknown}; known: {known}")
        return dataclasses.replace(config, **settings) if settings else config


@dataclasses.dataclass(frozen=True, kw_only=True)
class TreeConfig(Settings):
    """The settings every extractor has: the tree's depth and its pruning."""

    depth: int = setting(3, "maximum tree depth (>= 1)", check="depth")
    ccp_alpha: float = setting(
        PAPER_CCP_ALPHA,
        "cost-complexity pruning of every fit (the paper's 0.013)",
        check="nonnegative",
    )


def selection_episodes_setting():
    return setting(
        50,
        "episodes that score each candidate tree for selection (and GAIL's early stop): from "
        "the protocol's selection stream, never the reported evaluation",
        check="positive",
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class SplitConfig:
    """Extractors whose trees may split on weighted sums of features (oblique splits)."""

    split: str = setting(
        "axis",
        "'oblique': each split may test a weighted sum of two features (see gailjax.trees)",
        choices=trees.SPLITS,
    )


@dataclasses.dataclass(frozen=True, kw_only=True)
class IterativeConfig(TreeConfig):
    """Extractors that refit over rounds and choose among the rounds' trees."""

    iterations: int = setting(10, "rounds of data collection (one tree each)", check="positive")
    selection_episodes: int = selection_episodes_setting()


BETA_SCHEDULES = ("constant", "linear", "exponential")


@dataclasses.dataclass(frozen=True, kw_only=True)
class ScheduleConfig:
    """The expert/tree mixture ``beta_i E + (1 - beta_i) T`` of the DAgger family:

    constant:     beta_i = beta                 (beta = 0: the tree alone after the first batch)
    linear:       beta_i = max(0, 1 - i / iterations)
    exponential:  beta_i = decay ** i

    and ``beta_0 = 1`` always (the first round is the expert alone).
    """

    beta_schedule: str = setting(
        "exponential", "mixture schedule (beta_0 = 1)", choices=BETA_SCHEDULES
    )
    beta: float = setting(0.0, "beta of the constant schedule", check="mixing")
    decay: float = setting(0.5, "beta_i = decay**i (the exponential schedule)", check="mixing")

    def beta_at(self, iteration: int, iterations: int) -> float:
        return beta_schedule(self.beta_schedule, iteration, iterations, self.beta, self.decay)


def _check_mixing(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise GailjaxError(f"beta and decay must be in [0, 1], got {name}={value!r}")
    return float(value)


def beta_schedule(schedule: str, iteration: int, iterations: int, beta: float, decay: float):
    """``beta_i`` of :class:`ScheduleConfig`'s schedules (``beta_0 = 1`` always)."""
    checks.check_choice(schedule, BETA_SCHEDULES, "beta_schedule")
    if iteration == 0:
        return 1.0
    if schedule == "constant":
        return beta
    if schedule == "linear":
        return max(0.0, 1.0 - iteration / iterations)
    return decay**iteration


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One tree an algorithm produced on the way (an epoch, an iteration), with its score."""

    label: str
    tree: DecisionTreeClassifier
    arrays: TreeArrays
    reward: ReturnStats | None = None  # the algorithm's own evaluation, if it made one


@dataclasses.dataclass(frozen=True)
class Extraction:
    """An extracted tree: the selected one, how it was chosen, and what it was fitted on.

    ``tree`` is a plain scikit-learn estimator (usable without gailjax); ``arrays`` is its
    compiled form for batched JAX rollouts and fidelity.
    """

    algorithm: str
    env_name: str
    tree: DecisionTreeClassifier
    arrays: TreeArrays
    candidates: tuple[Candidate, ...]
    n_expert_pairs: int  # size of the expert data set at the end (the paper's column G)
    config: dict[str, Any]
    history: tuple[dict[str, Any], ...] = ()  # per-epoch/iteration diagnostics, if any
    expert_data: Dataset | None = None  # the final expert data set (state, expert action)
    # returns of the expert episodes the algorithm started from (the paper's columns H, I)
    expert_data_returns: tuple[float, ...] = ()
    # continuous actions: the box a regression tree's actions are clipped to (None: discrete)
    action_low: tuple[float, ...] | None = None
    action_high: tuple[float, ...] | None = None

    @property
    def selected(self) -> Candidate:
        """The candidate that was returned."""
        return next(c for c in self.candidates if c.label == self.config["selected"])

    @property
    def policy(self) -> Policy:
        return as_policy(
            self.arrays,
            name=f"{self.algorithm} tree",
            action_low=self.action_low,
            action_high=self.action_high,
        )


def tree_kind(env: EnvSpec) -> str:
    """The scikit-learn tree that acts in ``env``: a classifier (discrete actions) or a
    regressor (continuous actions, one output per action dimension)."""
    return "regressor" if env.continuous else "classifier"


def tree_policy(env: EnvSpec, arrays: TreeArrays, name: str = "tree") -> Policy:
    """A compiled tree as a policy of ``env``: a regression tree clipped to its action box."""
    if env.continuous:
        return as_policy(arrays, name, action_low=env.action_low, action_high=env.action_high)
    return as_policy(arrays, name)


def action_box(env: EnvSpec) -> dict[str, Any]:
    """The :class:`Extraction` fields of ``env``'s action box (empty for discrete actions)."""
    if not env.continuous:
        return {}
    return {"action_low": env.action_low, "action_high": env.action_high}


def require_discrete(env: EnvSpec, algorithm: str, reason: str) -> None:
    """Refuse continuous actions for ``algorithm``, saying why and what to use instead."""
    if env.continuous:
        raise GailjaxError(
            f"{algorithm}: {env.name} has continuous actions, and {reason}; extract with "
            "bc, dagger, viper or gail (viper, and gail's cost options, with an expert that has "
            "a critic), which work on continuous actions"
        )


def begin(config_class, config, settings: dict, env, expert: Policy):
    """What every extractor does first: its config (``config`` with ``settings`` replaced,
    checked), the environment, and the expert checked against it."""
    config = config_class.build(config, **settings)
    env = envs_lib.make(env)
    check_expert_for_env(expert, env)
    return config, env


def fit_round(
    states, actions, config: TreeConfig, seed: int, sample_weight=None, kind: str = "classifier"
):
    """One round's tree (a classifier, or a regressor for continuous actions: see
    :func:`tree_kind`): fitted with the config's depth and pruning, compiled for its depth."""
    tree = trees.fit(
        states,
        actions,
        max_depth=config.depth,
        ccp_alpha=config.ccp_alpha,
        sample_weight=sample_weight,
        random_state=seed,
        split=getattr(config, "split", "axis"),
        kind=kind,
    )
    return tree, trees.compile_tree(tree, config.depth)


def scored(env: EnvSpec, label: str, tree, arrays: TreeArrays, key, n_episodes: int):
    """A round's tree as a :class:`Candidate`, scored on ``n_episodes`` selection episodes."""
    stats = evaluate(env, tree_policy(env, arrays), key, n_episodes)
    return Candidate(label, tree, arrays, stats)


def best_candidate(candidates) -> int:
    """Index of the candidate with the highest mean evaluation return (the earliest on ties):
    Follow-The-Leader over every tree an algorithm produced."""
    return max(range(len(candidates)), key=lambda i: (candidates[i].reward.mean, -i))


def extraction_from_candidates(
    algorithm: str,
    env_name: str,
    candidates,
    *,
    config: dict[str, Any],
    expert_data: Dataset,
    history=(),
    best: int | None = None,
    expert_data_returns=(),
    action_low=None,
    action_high=None,
) -> Extraction:
    """The :class:`Extraction` that returns candidate ``best`` (default: the best by reward)."""
    candidates = tuple(candidates)
    best = best_candidate(candidates) if best is None else best
    chosen = candidates[best]
    return Extraction(
        algorithm=algorithm,
        env_name=env_name,
        tree=chosen.tree,
        arrays=chosen.arrays,
        candidates=candidates,
        n_expert_pairs=len(expert_data),
        config={**config, "selected": chosen.label},
        history=tuple(history),
        expert_data=expert_data,
        expert_data_returns=tuple(float(r) for r in expert_data_returns),
        action_low=action_low,
        action_high=action_high,
    )
