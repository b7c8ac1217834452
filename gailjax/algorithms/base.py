"""What every extraction algorithm shares: the :class:`Extraction` it returns, its
candidates, and the steps every run begins and ends with. The configs, their fields and the
beta schedules of the DAgger family live in :mod:`gailjax.settings` (importable without JAX,
so the command line's help is instant) and are re-exported here.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from sklearn.tree import DecisionTreeClassifier

from gailjax import envs as envs_lib
from gailjax import pruning, spaces, trees
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError
from gailjax.metrics import ReturnStats, return_stats
from gailjax.policies import Policy, check_expert_for_env
from gailjax.rollout import Dataset
from gailjax.settings import BETA_SCHEDULES as BETA_SCHEDULES
from gailjax.settings import IterativeConfig as IterativeConfig
from gailjax.settings import ScheduleConfig as ScheduleConfig
from gailjax.settings import Settings as Settings
from gailjax.settings import SplitConfig as SplitConfig
from gailjax.settings import TreeConfig
from gailjax.settings import beta_schedule as beta_schedule
from gailjax.settings import selection_episodes_setting as selection_episodes_setting
from gailjax.settings import setting as setting
from gailjax.trees import TreeArrays, as_policy


@dataclasses.dataclass(frozen=True)
class Candidate:
    """One tree an algorithm produced on the way (an epoch, an iteration), with its score."""

    label: str
    tree: DecisionTreeClassifier
    arrays: TreeArrays
    reward: ReturnStats | None = None  # the algorithm's own evaluation, if it made one
    # how it was pruned: the alpha it was fitted with (ccp_alpha "auto": the chosen one, with
    # every candidate of its pruning path); None for a tree no config pruned
    pruned: pruning.Pruned | None = None

    @property
    def ccp_alpha(self) -> float | None:
        return None if self.pruned is None else self.pruned.ccp_alpha


@dataclasses.dataclass(frozen=True)
class Extraction(spaces.ReadsItsSpace):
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
    # the action space the tree acts in (a box clips a regression tree's actions to its bounds)
    action_space: Any = None

    @property
    def selected(self) -> Candidate:
        """The candidate that was returned."""
        return next(c for c in self.candidates if c.label == self.config["selected"])

    @property
    def policy(self) -> Policy:
        return as_policy(
            self.arrays,
            name=f"{self.algorithm} tree",
            space=self.action_space,
        )


def tree_kind(env: EnvSpec) -> str:
    """The scikit-learn tree that acts in ``env``: its action space's (a classifier for
    discrete actions, a regressor, one output per action dimension, for a box)."""
    return env.action_space.tree_kind


def tree_policy(env: EnvSpec, arrays: TreeArrays, name: str = "tree") -> Policy:
    """A compiled tree as a policy of ``env``: acting as its action space takes the leaf's
    action (a box clips a regression tree's)."""
    return as_policy(arrays, name, space=env.action_space)


def require_discrete(env: EnvSpec, algorithm: str, reason: str) -> None:
    """Refuse continuous actions for ``algorithm``, saying why and what to use instead (an
    algorithm's own statement of what it needs, not a fork: it runs on one kind only)."""
    if env.continuous:
        raise GailjaxError(
            f"{algorithm}: {env.name} has continuous actions, and {reason}; extract with "
            "bc, dagger, viper or gail (viper, and gail's cost options, with an expert that has "
            "a critic), which work on continuous actions"
        )


def require_jax(env: EnvSpec, algorithm: str, reason: str) -> None:
    """Refuse a host (gymnasium) environment for ``algorithm``, saying why."""
    from gailjax.host import require_jax as refuse_host

    refuse_host(env, algorithm, reason)


def begin(config_class, config, settings: dict, env, expert: Policy):
    """What every extractor does first: its config (``config`` with ``settings`` replaced,
    checked), the environment, and the expert checked against it."""
    config = config_class.build(config, **settings)
    env = envs_lib.make(env)
    check_expert_for_env(expert, env)
    return config, env


def fit_round(
    states,
    actions,
    config: TreeConfig,
    seed: int,
    sample_weight=None,
    kind: str = "classifier",
    *,
    env: EnvSpec,
    key,
) -> tuple[Any, TreeArrays, pruning.Pruned]:
    """One round's tree (a classifier, or a regressor for continuous actions: see
    :func:`tree_kind`): fitted with the config's depth and pruning, compiled for its depth.
    ``ccp_alpha="auto"`` chooses the pruning on ``config.pruning_episodes`` episodes of ``key``
    (:func:`gailjax.pruning.pruning_key` of the run's selection stream and the round)."""
    fit = pruning.Fit(
        states,
        actions,
        key,
        max_depth=config.depth,
        random_state=seed,
        sample_weight=sample_weight,
        split=getattr(config, "split", "axis"),
        kind=kind,
    )
    pruned = pruning.fit_pruned(env, fit, config.ccp_alpha, config.pruning_episodes)
    return pruned.tree, trees.compile_tree(pruned.tree, config.depth), pruned


def scored(
    env: EnvSpec,
    label: str,
    tree,
    arrays: TreeArrays,
    key,
    n_episodes: int,
    pruned: pruning.Pruned | None = None,
):
    """A round's tree as a :class:`Candidate`, scored on ``n_episodes`` selection episodes
    through the auto pruning's :func:`~gailjax.pruning.padded_tree_returns` (the same episodes
    and returns as a rollout of the tree alone; on a jax env the same program as the
    pruning's, traced once a process; on a host env its episodes stepped there)."""
    stats = return_stats(pruning.padded_tree_returns(env, [arrays], [key], n_episodes)[0])
    return Candidate(label, tree, arrays, stats, pruned)


def pruning_config(chosen: Candidate) -> dict[str, Any]:
    """What an extraction's config records of the returned tree's pruning: the alpha it was
    fitted with (``ccp_alpha_chosen``) and, chosen by ``"auto"``, every candidate alpha with
    its leaves and mean return on the pruning episodes."""
    if chosen.pruned is None:
        return {}
    out: dict[str, Any] = {"ccp_alpha_chosen": chosen.pruned.ccp_alpha}
    if chosen.pruned.candidates:
        out["pruning_candidates"] = list(chosen.pruned.candidates)
    return out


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
    action_space=None,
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
        config={**config, "selected": chosen.label, **pruning_config(chosen)},
        history=tuple(history),
        expert_data=expert_data,
        expert_data_returns=tuple(float(r) for r in expert_data_returns),
        action_space=action_space,
    )
