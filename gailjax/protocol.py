"""THE evaluation protocol: independent key streams from one seed, and one evaluation of trees.

Key streams. From one integer seed, five streams that share nothing:

==============  ==================================================================================
``training``    the episodes an algorithm learns from: its expert episodes (``expert_data``, the
                same for every algorithm with the same seed, so BC and GAIL of one run train on
                identical pairs) and its roll-ins, generator rollouts and DAgger steps
``algorithm``   algorithm-internal draws: starting trees, discriminator weights and dropout,
                resampling, acceptance coins, AggreVaTe's branch times
``selection``   episodes that choose among an algorithm's candidate trees (Follow-The-Leader,
                successive halving, GAIL's early stop and the expert return it compares with)
``evaluation``  the chosen tree's final evaluation episodes (reward, fidelity on its own states,
                trajectory similarity) and the expert's episodes from the same start states
``test_set``    the expert episodes of the fidelity test set
==============  ==================================================================================

Each stream is ``fold_in(key(seed), TAG)`` with its own 32-bit constant ``TAG``, and an
algorithm receives only :class:`AlgorithmKeys` (never the root key nor the evaluation and
test-set streams). Why constants and not ``split``: with partitionable threefry (JAX's default),
``fold_in(k, i) == split(k, n)[i]``, so an evaluation key made as ``fold_in(key(seed), 1)``
is exactly the second key of any ``split(key(seed), n)`` an algorithm makes. Under the root,
only ``fold_in`` with these tags is ever used; a collision would need a split of the root into
more than ``min(TAGS) > 10**8`` keys.

Evaluation (the paper's protocol, :func:`evaluate_trees`): for each tree, its return over
``n_episodes`` episodes of the evaluation stream; its fidelity on the expert test set (the
fraction of the test set's (state, expert action) pairs where the tree picks the expert's
action) and on its own evaluation states labelled by the expert; and the per-feature
Wasserstein-1 distance between those states and the expert's states in episodes from the same
start states. One :class:`Evaluation` record carries them, and the CLI's results.json, the
report's metrics.json and the sweep's rows all serialise it with :meth:`Evaluation.to_dict`.

Continuous actions (a regression tree, a continuous expert): "the same action" becomes "within
``tolerance`` of the action range" (:data:`gailjax.metrics.FIDELITY_DEFINITIONS`, default 10%),
and the record adds the mean absolute action error and R^2 on the same two sets of states. Every
record says which definition its fidelities use (``fidelity_definition``: ``"exact"`` or
``"tolerance"``, with ``fidelity_tolerance``).

``pairing="next_state"`` (reproducing the original code) also reports
``fidelity_shifted_pairs``: fidelity on the test set's ``(s_{t+1}, a_t)`` pairs, the shifted
set the original code measured on; ``fidelity_expert_states`` stays the true ``(s_t, a_t)``
fidelity.
"""

from __future__ import annotations

import dataclasses
import zlib
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor

from gailjax import envs as envs_lib
from gailjax import metrics, trees
from gailjax.checks import check_episodes, check_seed
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.policies import Policy, check_expert_for_env, nonfinite_message
from gailjax.rollout import Trajectories, rollout, rollout_batch, stack_members, unstack_members
from gailjax.settings import PROTOCOL_VERSION as PROTOCOL_VERSION  # the stores read it too

STREAMS = ("training", "algorithm", "selection", "evaluation", "test_set")
TAGS = {name: zlib.crc32(f"gailjax protocol: {name}".encode()) for name in STREAMS}


class Streams(NamedTuple):
    """The five independent key streams of one seed."""

    training: jax.Array
    algorithm: jax.Array
    selection: jax.Array
    evaluation: jax.Array
    test_set: jax.Array


class AlgorithmKeys(NamedTuple):
    """What an extraction algorithm may draw from: never an evaluation or test-set key."""

    expert_data: jax.Array  # the expert episodes it starts from (shared across algorithms)
    training: jax.Array  # every further training episode (roll-ins, generator rollouts)
    algorithm: jax.Array  # internal draws
    selection: jax.Array  # candidate-selection episodes


def streams(seed: int) -> Streams:
    """The key streams of ``seed`` (an integer in ``[0, 2**32)``)."""
    root = jax.random.key(check_seed(seed))
    return Streams(*(jax.random.fold_in(root, TAGS[name]) for name in STREAMS))


def algorithm_keys(seed: int) -> AlgorithmKeys:
    """The keys an algorithm run with ``seed`` uses; derived only from the training,
    algorithm and selection streams."""
    s = streams(seed)
    return AlgorithmKeys(
        expert_data=jax.random.fold_in(s.training, 0),
        training=jax.random.fold_in(s.training, 1),
        algorithm=s.algorithm,
        selection=s.selection,
    )


def evaluation_key(seed: int, replicate: int = 0) -> jax.Array:
    """The key of the final evaluation episodes of run ``seed`` (``replicate``: several trees of
    one run, e.g. the paper's 3 BC baselines, each evaluated on its own fresh episodes)."""
    return jax.random.fold_in(streams(seed).evaluation, int(replicate))


def expert_test_set(env: str | EnvSpec, expert: Policy, seed: int, n_episodes: int = 100):
    """The fidelity test set: ``n_episodes`` expert episodes from the test-set stream of
    ``seed``. A sweep shares one (its ``test_seed``) across all its runs."""
    n_episodes = check_episodes(n_episodes, "n_test_episodes")
    return rollout(env, expert, streams(seed).test_set, n_episodes)


# --- the record -----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """How good and how faithful one tree is, measured by the protocol."""

    reward: metrics.ReturnStats  # the tree's return over the evaluation episodes
    expert_reward: metrics.ReturnStats  # the expert's, from the same start states
    fidelity_expert_states: float  # on the expert test set's (s_t, a_t) pairs
    fidelity_own_states: float  # on the tree's evaluation states, labelled by the expert
    trajectory_similarity: float  # mean over features of the Wasserstein-1 distances
    trajectory_similarity_per_feature: tuple[float, ...]
    n_test_episodes: int
    n_test_pairs: int
    pairing: str = "state"
    fidelity_shifted_pairs: float | None = None  # pairing="next_state": on (s_{t+1}, a_t)
    # which fidelity: "exact" (discrete: the same action) or "tolerance" (continuous: within
    # fidelity_tolerance x the action range in every dimension)
    fidelity_definition: str = "exact"
    fidelity_tolerance: float | None = None
    # continuous actions only: mean absolute action error and R^2 against the expert's actions
    mean_abs_error_expert_states: float | None = None
    mean_abs_error_own_states: float | None = None
    r2_expert_states: float | None = None
    r2_own_states: float | None = None

    # the fields only some action spaces measure (a box's tolerance and action errors): in the
    # serialised record where measured
    SPACE_FIELDS = (
        "fidelity_tolerance",
        "mean_abs_error_expert_states",
        "mean_abs_error_own_states",
        "r2_expert_states",
        "r2_own_states",
    )

    @property
    def continuous(self) -> bool:
        """Whether the fidelities are within a tolerance (continuous actions); for reading."""
        return self.fidelity_definition == "tolerance"

    def to_dict(self) -> dict[str, Any]:
        """The one serialised form (results.json, metrics.json, sweep rows)."""
        measured = {
            name: getattr(self, name)
            for name in self.SPACE_FIELDS
            if getattr(self, name) is not None
        }
        return {
            "protocol": PROTOCOL_VERSION,
            "reward": self.reward.to_dict(),
            "expert_reward": self.expert_reward.to_dict(),
            "fidelity_expert_states": self.fidelity_expert_states,
            "fidelity_own_states": self.fidelity_own_states,
            "trajectory_similarity": self.trajectory_similarity,
            "trajectory_similarity_per_feature": list(self.trajectory_similarity_per_feature),
            "n_test_episodes": self.n_test_episodes,
            "n_test_pairs": self.n_test_pairs,
            "pairing": self.pairing,
            "fidelity_shifted_pairs": self.fidelity_shifted_pairs,
            "fidelity_definition": self.fidelity_definition,
            "fidelity_defined_as": metrics.FIDELITY_DEFINITIONS[self.fidelity_definition],
            **measured,
        }


class EvaluationWithEpisodes(NamedTuple):
    """An :class:`Evaluation` with the episodes it was measured on (for plots and leaf
    statistics: the report draws these instead of rolling out again)."""

    record: Evaluation
    test_set: Trajectories  # expert episodes (the fidelity test set)
    expert_episodes: Trajectories  # expert, from the evaluation start states
    tree_episodes: Trajectories  # the tree, from the same start states


Evaluated = EvaluationWithEpisodes  # the old name (kept for one release)


# --- evaluating -----------------------------------------------------------------------------------


def _measure(env: EnvSpec, expert: Policy, policy: Policy, key, test_set, n_episodes, tolerance):
    """One policy's evaluation episodes and its :class:`~gailjax.spaces.Agreement` with the
    expert on the test set's true and shifted pairs and on its own states (labelled by the
    expert), as the space defines agreement (``tolerance``: its absolute tolerance); jittable
    (vmapped over tree stacks)."""
    own = rollout_batch(env, policy, key, n_episodes)
    return _agreements(env, expert, policy, own, test_set, tolerance)


def _agreements(env: EnvSpec, expert: Policy, policy: Policy, own, test_set, tolerance):
    """The measurement part of :func:`_measure`, given the policy's own episodes ``own``
    (rolled out inside jit, or on the host for a gymnasium environment)."""
    space = env.action_space

    def agreement(states, labels, mask):
        return metrics.agreement_batch(policy, states, labels, mask, space, tolerance)

    on_test = agreement(test_set.obs, test_set.actions, test_set.mask)
    shifted = agreement(test_set.next_obs, test_set.actions, test_set.mask)
    labels = metrics.policy_actions(
        expert, own.obs.reshape(-1, env.obs_dim), jax.random.key(0), space
    ).reshape(own.actions.shape)
    on_own = agreement(own.obs, labels, own.mask)
    unlabelled = jnp.sum(space.missing(labels) & own.mask)  # the expert's NaN or inf
    return own, on_test, shifted.fidelity, on_own, unlabelled


def _measure_stack(env, expert, arrays, keys, test_set, n_episodes: int, tolerance):
    def one(tree_arrays, key):
        policy = trees.as_policy(tree_arrays, space=env.action_space)
        return _measure(env, expert, policy, key, test_set, n_episodes, tolerance)

    return jax.vmap(one)(arrays, keys)


_measure_stack_jit = jax.jit(_measure_stack, static_argnames=("n_episodes",))


def _agreements_stack(env, expert, arrays, owns, test_set, tolerance):
    def one(tree_arrays, own):
        policy = trees.as_policy(tree_arrays, space=env.action_space)
        return _agreements(env, expert, policy, own, test_set, tolerance)

    return jax.vmap(one)(arrays, owns)


_agreements_stack_jit = jax.jit(_agreements_stack)


def _measure_stack_on_host(env, expert, arrays, keys, test_set, n_episodes: int, tolerance):
    """:func:`_measure_stack` for a host environment: each tree's episodes stepped on the host
    (its policy one jitted call per step), then the same measurement, batched, in one call."""
    from gailjax import host

    owns = []
    for tree_arrays, key in zip(unstack_members(arrays), keys, strict=True):
        policy = trees.as_policy(tree_arrays, space=env.action_space)
        owns.append(host.rollout(env, policy, key, n_episodes))
    owns = stack_members(owns)
    return _agreements_stack_jit(env, expert, arrays, owns, test_set, tolerance)


def _as_sklearn(tree) -> DecisionTreeClassifier | DecisionTreeRegressor:
    tree = getattr(tree, "tree", tree)  # an Extraction
    if not isinstance(tree, trees.SKLEARN_TREES) or not hasattr(tree, "tree_"):
        raise GailjaxTypeError(
            f"tree: expected a fitted DecisionTreeClassifier, DecisionTreeRegressor or an "
            f"Extraction, got {type(tree).__name__}"
        )
    return tree


def evaluate_trees(
    env: str | EnvSpec,
    expert: Policy,
    tree_list,
    keys,
    test_set: Trajectories,
    *,
    n_episodes: int = 100,
    pairing: str = "state",
    pad_depth: int | None = None,
    tolerance: float = metrics.DEFAULT_TOLERANCE,
) -> list[EvaluationWithEpisodes]:
    """Evaluate several trees by the protocol in one batched call; one
    :class:`EvaluationWithEpisodes` each.

    Args:
      env: environment name or spec.
      expert: the policy the trees explain (labels own states, rolls out the expert episodes).
      tree_list: fitted scikit-learn trees or :class:`~gailjax.algorithms.Extraction` s.
      keys: one evaluation key per tree (:func:`evaluation_key`); trees with the same key are
        evaluated on the same episodes, and the expert's episodes are rolled out once per key.
      test_set: the expert test set (:func:`expert_test_set`).
      n_episodes: evaluation episodes per tree.
      pairing: the algorithms' pairing; ``"next_state"`` also reports ``fidelity_shifted_pairs``.
      pad_depth: compile every tree padded to this depth (default: the deepest), so stacks of
        mixed depths share compiled code.
      tolerance: continuous actions: the fidelity tolerance, a fraction of the action range.
    """
    env = envs_lib.make(env)
    check_expert_for_env(expert, env)
    n_episodes = check_episodes(n_episodes, "n_episodes")
    if pairing not in ("state", "next_state"):
        raise GailjaxError(f"pairing: expected 'state' or 'next_state', got {pairing!r}")
    sk_trees = [_as_sklearn(t) for t in tree_list]
    keys = list(keys)
    if not sk_trees or len(keys) != len(sk_trees):
        raise GailjaxError(f"keys: expected one key per tree ({len(sk_trees)}), got {len(keys)}")
    _check_trees_for_env(sk_trees, env)
    tolerance = metrics.check_tolerance(
        metrics.DEFAULT_TOLERANCE if tolerance is None else tolerance
    )
    arrays = _stacked(sk_trees, pad_depth)
    own, fid_test, fid_shifted, fid_own, extras = _measure_all(
        env, expert, arrays, keys, test_set, n_episodes, tolerance
    )
    n_test_pairs = int(np.asarray(test_set.mask).sum())
    expert_by_key: dict[bytes, Trajectories] = {}
    out = []
    for m, key in enumerate(keys):
        key_id = np.asarray(jax.random.key_data(key)).tobytes()
        if key_id not in expert_by_key:
            expert_by_key[key_id] = rollout(env, expert, key, n_episodes)
        expert_episodes = expert_by_key[key_id]
        tree_episodes = jax.tree.map(lambda x, m=m: x[m], own)
        similarity = metrics.trajectory_similarity(expert_episodes, tree_episodes)
        record = Evaluation(
            reward=metrics.return_stats(tree_episodes.returns),
            expert_reward=metrics.return_stats(expert_episodes.returns),
            fidelity_expert_states=float(fid_test[m]),
            fidelity_own_states=float(fid_own[m]),
            trajectory_similarity=similarity["mean"],
            trajectory_similarity_per_feature=tuple(similarity["per_feature"]),
            n_test_episodes=int(np.asarray(test_set.mask).shape[0]),
            n_test_pairs=n_test_pairs,
            pairing=pairing,
            fidelity_shifted_pairs=float(fid_shifted[m]) if pairing == "next_state" else None,
            fidelity_definition=env.action_space.fidelity_definition,
            fidelity_tolerance=env.action_space.recorded_tolerance(tolerance),
            **{name: float(values[m]) for name, values in extras.items()},
        )
        out.append(EvaluationWithEpisodes(record, test_set, expert_episodes, tree_episodes))
    return out


def _check_trees_for_env(sk_trees, env: EnvSpec) -> None:
    for t in sk_trees:
        if t.n_features_in_ != env.obs_dim:
            raise GailjaxError(
                f"tree: fitted on {t.n_features_in_} features, {env.name} has {env.obs_dim}"
            )
        env.action_space.check_tree(t, env.name)


def _stacked(sk_trees, pad_depth: int | None) -> trees.TreeArrays:
    """The trees compiled to one depth (default: the deepest) and stacked ``[G, ...]``."""
    natural = [trees.compile_tree(t) for t in sk_trees]
    depth = pad_depth or max(a.max_depth for a in natural)
    return stack_members(
        [
            a if a.max_depth == depth else trees.compile_tree(t, depth)
            for a, t in zip(natural, sk_trees, strict=True)
        ]
    )


def _measure_all(env: EnvSpec, expert, arrays, keys, test_set, n_episodes: int, tolerance):
    """The batched measurement of every tree (one jitted call), on the host: its own episodes,
    fidelity on the test set (true and shifted pairs) and on its own states, and the agreement
    numbers beyond fidelity that the action space measures (a box's action errors and R^2),
    named as the record's fields."""
    absolute = env.action_space.absolute_tolerance(tolerance)
    measure = _measure_stack_on_host if env.on_host else _measure_stack_jit
    own, on_test, fid_shifted, on_own, unlabelled = measure(
        env, expert, arrays, jnp.stack(keys), test_set, n_episodes, absolute
    )
    if int(np.asarray(unlabelled).sum()):
        raise GailjaxError(nonfinite_message(expert, int(np.asarray(unlabelled).sum())))
    extras = {}
    for on, where in ((on_test, "expert_states"), (on_own, "own_states")):
        extras.update({f"{name}_{where}": np.asarray(v) for name, v in on.extras().items()})
    own = jax.tree.map(np.asarray, own)
    fid_test, fid_shifted, fid_own = map(
        np.asarray, (on_test.fidelity, fid_shifted, on_own.fidelity)
    )
    return own, fid_test, fid_shifted, fid_own, extras


def evaluate_tree(
    env: str | EnvSpec,
    expert: Policy,
    tree,
    *,
    seed: int = 0,
    n_episodes: int = 100,
    n_test_episodes: int | None = None,
    test_set: Trajectories | None = None,
    pairing: str | None = None,
    replicate: int = 0,
    tolerance: float | None = None,
) -> EvaluationWithEpisodes:
    """Evaluate one tree (or :class:`~gailjax.algorithms.Extraction`) by the protocol.

    ``seed`` names the run: its evaluation stream gives the ``n_episodes`` evaluation episodes
    and its test-set stream the ``n_test_episodes`` (default ``n_episodes``) expert episodes of
    the fidelity test set, unless ``test_set`` is given. ``pairing`` defaults to the
    extraction's. Pass the seed the tree was extracted with: its evaluation and test episodes
    are then independent of every episode the algorithm trained or selected on.
    ``tolerance`` (continuous actions) defaults to the extraction's config, else 10%.
    """
    seed = check_seed(seed)
    env = envs_lib.make(env)
    _check_trees_for_env([_as_sklearn(tree)], env)  # before the test set is rolled out
    if tolerance is None:
        tolerance = getattr(tree, "config", {}).get("tolerance") or metrics.DEFAULT_TOLERANCE
    if pairing is None:
        pairing = getattr(tree, "config", {}).get("pairing", "state")
    if test_set is None:
        test_set = expert_test_set(env, expert, seed, n_test_episodes or n_episodes)
    (evaluated,) = evaluate_trees(
        env,
        expert,
        [tree],
        [evaluation_key(seed, replicate)],
        test_set,
        n_episodes=n_episodes,
        pairing=pairing,
        tolerance=tolerance,
    )
    return evaluated
