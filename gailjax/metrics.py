"""How good and how faithful a policy is: returns over episodes, and fidelity to an expert.

Fidelity of a policy ``pi`` to an expert on states ``s_1..s_N`` with expert actions ``a_i``::

    fidelity = (1/N) * sum_i [pi(s_i) == a_i]

:func:`fidelity_batch` is the one jittable implementation; every algorithm, report and public
helper below calls it.

Continuous actions (``a_i`` in a box of range ``R = high - low`` per dimension) have no "same
action"; fidelity within a tolerance ``tau`` (a fraction of the range, default 10%) is::

    fidelity_tau = (1/N) * sum_i [ max_j |pi(s_i)_j - a_ij| / R_j <= tau ]

reported with the mean absolute action error ``(1/(N k)) sum_ij |pi(s_i)_j - a_ij|`` and the
coefficient of determination ``R^2 = 1 - sum (pi(s) - a)^2 / sum (a - mean(a))^2`` (averaged
over action dimensions, as scikit-learn's ``r2_score``). :func:`action_agreement_batch` is the
one jittable implementation of the three. :data:`FIDELITY_DEFINITIONS` names both definitions;
every record that carries a fidelity says which one it used.

:func:`trajectory_similarity` compares where two policies go: the per-feature Wasserstein-1
distance between the states an expert and a tree visit.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

from gailjax.checks import check_states
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.policies import Expert, Policy, check_action, check_labels
from gailjax.rollout import Trajectories, rollout
from gailjax.spaces import DEFAULT_TOLERANCE as DEFAULT_TOLERANCE
from gailjax.spaces import INDEX, SPACES, Agreement, Box, Discrete
from gailjax.spaces import check_tolerance as check_tolerance


class ReturnStats(NamedTuple):
    """Episode returns of a policy: summary statistics and the raw returns."""

    mean: float
    std: float
    min: float
    max: float
    n_episodes: int
    returns: np.ndarray

    def to_dict(self) -> dict:
        return {
            "mean": self.mean,
            "std": self.std,
            "min": self.min,
            "max": self.max,
            "n_episodes": self.n_episodes,
        }

    def __str__(self) -> str:
        return (
            f"{self.mean:.2f} +- {self.std:.2f} "
            f"(min {self.min:g}, max {self.max:g}, n={self.n_episodes})"
        )


def return_stats(returns) -> ReturnStats:
    r = np.asarray(returns, dtype=np.float64)
    return ReturnStats(
        mean=float(r.mean()),
        std=float(r.std()),
        min=float(r.min()),
        max=float(r.max()),
        n_episodes=int(r.size),
        returns=r,
    )


def episode_returns(env: str | EnvSpec, policy: Policy, key, n_episodes: int = 100) -> ReturnStats:
    """Mean, std, min and max episode return of ``policy`` over ``n_episodes`` episodes of
    ``key`` (any policy; :func:`gailjax.protocol.evaluate_tree` is the whole protocol)."""
    return return_stats(rollout(env, policy, key, n_episodes).returns)


evaluate = episode_returns  # the old name of episode_returns (kept for one release)


# --- fidelity -------------------------------------------------------------------------------------

FIDELITY_DEFINITIONS = {
    "exact": "fraction of states where the tree's action equals the expert's",
    "tolerance": "fraction of states where |tree action - expert action| <= tolerance x the "
    "action range, in every action dimension",
}


def policy_actions(policy: Policy, states: jax.Array, key: jax.Array, space=None) -> jax.Array:
    """``policy``'s action for each of ``states [N, obs_dim]``: ``[N, *space.shape]`` of the
    space's dtype (``space`` an action space; None: int32 indices ``[N]``); jittable."""
    keys = jax.random.split(key, states.shape[0])
    return jax.vmap(lambda s, k: check_action(policy.act(s, k), policy.name, space))(states, keys)


def agreement_batch(
    policy: Policy,
    states: jax.Array,
    expert_actions: jax.Array,
    mask: jax.Array | None,
    space,
    tolerance=None,
    key: jax.Array | None = None,
) -> Agreement:
    """How ``policy`` agrees with ``expert_actions`` on ``states [..., obs_dim]`` in ``space``:
    its :class:`~gailjax.spaces.Agreement` (the fidelity of the space's definition, and a box's
    mean absolute error and R^2), over the entries where ``mask`` (``[...]``, optional);
    ``tolerance`` the space's absolute tolerance (:meth:`~gailjax.spaces.Box.absolute_tolerance`).
    Jittable: the one implementation every fidelity below calls."""
    flat_states = states.reshape(-1, states.shape[-1])
    key = jax.random.key(0) if key is None else key
    predicted = policy_actions(policy, flat_states, key, space)
    weight = None if mask is None else mask.reshape(-1).astype(jnp.float32)
    return space.agreement(predicted, expert_actions, weight, tolerance)


def fidelity_batch(
    policy: Policy,
    states: jax.Array,
    expert_actions: jax.Array,
    mask: jax.Array | None = None,
    key: jax.Array | None = None,
) -> jax.Array:
    """Fraction of (valid) states where ``policy`` picks the expert's action; jittable.

    Args:
      policy: the policy under test (usually a tree).
      states: ``[..., obs_dim]`` states.
      expert_actions: ``[...]`` the expert's actions in those states.
      mask: optional ``[...]`` bool, which entries count (padded trajectories).
      key: for stochastic policies; deterministic ones ignore it.
    """
    return agreement_batch(policy, states, expert_actions, mask, INDEX, key=key).fidelity


_fidelity_jit = jax.jit(fidelity_batch)


def fidelity(policy: Policy, states, expert_actions, mask=None, *, n_actions=None) -> float:
    """Checked :func:`fidelity_batch`: vectorised over any number of states.

    ``states`` ``[N, obs_dim]`` (or ``[E, T, obs_dim]`` with a ``mask``), ``expert_actions`` the
    matching integer actions, each in ``[0, n_actions)`` (``n_actions``: checked where given, or
    where ``policy`` says it, an expert or a tree made with an action space; otherwise in int32:
    labels are never wrapped). A tree's or expert's state width is checked too.
    """
    if not isinstance(policy, Policy):
        raise GailjaxTypeError(
            f"policy: expected a gailjax Policy (e.g. extraction.policy), got "
            f"{type(policy).__name__}"
        )
    states_arr = np.asarray(states)
    if states_arr.ndim < 2:
        raise GailjaxError(f"states: expected shape [N, obs_dim], got {states_arr.shape}")
    if states_arr.size == 0:
        raise GailjaxError(
            f"states: empty (shape {states_arr.shape}); fidelity needs at least one state"
        )
    check_states(states_arr.reshape(-1, states_arr.shape[-1]), name="states", allow_inf=True)
    width = _state_width(policy)
    if width is not None and states_arr.shape[-1] != width:
        raise GailjaxError(
            f"states: {policy.name!r} takes states of {width} features, got {states_arr.shape[-1]}"
        )
    actions_arr = np.asarray(expert_actions)
    if actions_arr.dtype == bool or not np.issubdtype(actions_arr.dtype, np.integer):
        raise GailjaxTypeError(
            f"expert_actions: expected integer action indices, got dtype {actions_arr.dtype} "
            "(for continuous actions use gailjax.metrics.action_agreement, the fidelity within a "
            "tolerance)"
        )
    # the policy's own space where it has one (an expert's, a tree's), else any int32 index
    space = Discrete(n_actions) if n_actions is not None else _declared_space(policy) or INDEX
    if space.fidelity_definition != "exact":  # this function is the exact match's
        raise GailjaxTypeError(
            f"policy: {policy.name!r} acts in a box of continuous actions; use "
            "gailjax.metrics.action_agreement (the fidelity within a tolerance)"
        )
    actions_arr = space.check_labels(actions_arr, "expert_actions")
    if actions_arr.shape != states_arr.shape[:-1]:
        raise GailjaxError(
            f"expert_actions: expected shape {states_arr.shape[:-1]} to match states "
            f"{states_arr.shape}, got {actions_arr.shape}"
        )
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != actions_arr.shape:
            raise GailjaxError(f"mask: expected shape {actions_arr.shape}, got {mask.shape}")
        if not mask.any():
            raise GailjaxError("mask: no valid state to measure fidelity on")
    elif actions_arr.size == 0:
        raise GailjaxError("states: empty; fidelity needs at least one state")
    return float(
        _fidelity_jit(
            policy,
            states_arr.astype(np.float32, copy=False),
            actions_arr,
            None if mask is None else jnp.asarray(mask),
        )
    )


class ActionAgreement(NamedTuple):
    """How close a continuous policy's actions are to the expert's (see the module docstring)."""

    fidelity: jax.Array | float  # within tolerance x range in every dimension
    mean_abs_error: jax.Array | float  # in the action's units
    r2: jax.Array | float  # 1 = the expert's actions exactly; 0 = no better than their mean


def action_agreement_batch(
    policy: Policy,
    states: jax.Array,
    expert_actions: jax.Array,
    mask: jax.Array | None,
    tolerance: jax.Array,
    key: jax.Array | None = None,
) -> ActionAgreement:
    """Tolerance fidelity, mean absolute error and R^2 of a continuous ``policy`` against
    ``expert_actions [..., action_dim]`` on ``states [..., obs_dim]``; jittable.

    ``tolerance`` is the absolute tolerance per action dimension ``[action_dim]`` (the fraction
    times the range); ``mask`` (``[...]``, optional) says which entries count.
    """
    # a box of the labels' width: the action check and the agreement read its dimension only
    # (the bounds are in ``tolerance``), so unit bounds stand in for the environment's
    space = Box((0.0,) * expert_actions.shape[-1], (1.0,) * expert_actions.shape[-1])
    return ActionAgreement(
        *agreement_batch(policy, states, expert_actions, mask, space, tolerance, key)
    )


_agreement_jit = jax.jit(action_agreement_batch)


def action_agreement(
    policy: Policy,
    states,
    expert_actions,
    mask=None,
    *,
    action_low,
    action_high,
    tolerance: float = DEFAULT_TOLERANCE,
) -> ActionAgreement:
    """Checked :func:`action_agreement_batch` for continuous actions: ``states [N, obs_dim]``
    (or ``[E, T, obs_dim]`` with a ``mask``), ``expert_actions [N, action_dim]``, the action box
    ``[action_low, action_high]`` and ``tolerance`` as a fraction of its range (default 10%)."""
    if not isinstance(policy, Policy):
        raise GailjaxTypeError(f"policy: expected a gailjax Policy, got {type(policy).__name__}")
    tolerance = check_tolerance(tolerance)
    space = Box(action_low, action_high)  # finite bounds, low < high, one shape
    states_arr = np.asarray(states, np.float32)
    actions_arr = space.check_labels(expert_actions, "expert_actions")
    if states_arr.ndim < 2 or states_arr.size == 0:
        raise GailjaxError(f"states: expected a non-empty [N, obs_dim], got {states_arr.shape}")
    check_states(states_arr.reshape(-1, states_arr.shape[-1]), name="states", allow_inf=True)
    width = _state_width(policy)
    if width is not None and states_arr.shape[-1] != width:
        raise GailjaxError(
            f"states: {policy.name!r} takes states of {width} features, got {states_arr.shape[-1]}"
        )
    if actions_arr.shape != (*states_arr.shape[:-1], space.dim):
        raise GailjaxError(
            f"expert_actions: expected shape {(*states_arr.shape[:-1], space.dim)} (states and "
            f"{space.dim} action dimensions), got {actions_arr.shape}"
        )
    if mask is not None:
        mask = np.asarray(mask, bool)
        if mask.shape != states_arr.shape[:-1]:
            raise GailjaxError(f"mask: expected shape {states_arr.shape[:-1]}, got {mask.shape}")
        if not mask.any():
            raise GailjaxError("mask: no valid state to measure fidelity on")
    absolute = space.absolute_tolerance(tolerance)
    out = _agreement_jit(
        policy, states_arr, actions_arr, None if mask is None else jnp.asarray(mask), absolute
    )
    return ActionAgreement(*(float(x) for x in out))


def _declared_space(policy: Policy):
    """The action space ``policy`` says it acts in, where it says: an expert's, or a tree's made
    with one (:func:`gailjax.trees.as_policy` with ``space``); None otherwise."""
    space = getattr(policy, "action_space", None)
    if space is None:
        space = getattr(policy.act_fn, "space", None)
    return space if isinstance(space, SPACES) else None


def _state_width(policy: Policy) -> int | None:
    """How many features ``policy`` reads, where it says: a compiled tree or an expert."""
    if isinstance(policy, Expert):
        return policy.obs_dim
    return getattr(policy.params, "n_features", None)


def fidelity_on_trajectories(policy: Policy, traj: Trajectories, labeller: Policy | None = None):
    """Fidelity on the valid states of ``traj``.

    With ``labeller=None`` the recorded actions are the expert's (expert trajectories); otherwise
    every visited state is labelled by ``labeller`` (e.g. the expert on a tree's own states).
    """
    labels = traj.actions
    if labeller is not None:
        labels = _label_jit(labeller, traj.obs)
        check_labels(labeller, labels, traj.mask)
    return fidelity(policy, traj.obs, labels, traj.mask)


def _label(labeller: Policy, states: jax.Array) -> jax.Array:
    space = _declared_space(labeller) or INDEX  # a plain policy: indices
    flat = states.reshape(-1, states.shape[-1])
    actions = policy_actions(labeller, flat, jax.random.key(0), space)
    return actions.reshape(*states.shape[:-1], *space.shape)


_label_jit = jax.jit(_label)


def label_states(labeller: Policy, states) -> jax.Array:
    """``labeller``'s action in each of ``states [..., obs_dim]`` (e.g. the expert relabelling
    a tree's visited states); one jitted call. An expert with NaN or inf values in any of the
    states is an error, and so is a label outside the labeller's action space."""
    labels = _label_jit(labeller, jnp.asarray(states, jnp.float32))
    check_labels(labeller, labels)
    (_declared_space(labeller) or INDEX).check_labels(labels, f"labeller {labeller.name!r}")
    return labels


# --- trajectory similarity ------------------------------------------------------------------------


def trajectory_similarity(expert_traj: Trajectories, tree_traj: Trajectories) -> dict:
    """How far apart the expert's and the tree's visited-state distributions are, per feature.

    For each feature ``j``, with ``P_j`` the distribution of ``s[j]`` over the expert's valid steps
    (``mask`` True) and ``Q_j`` the same over the tree's, the 1-D Wasserstein-1 distance is::

        W_j = integral |F_P(x) - F_Q(x)| dx = integral_0^1 |F_P^-1(u) - F_Q^-1(u)| du

    (``F`` the empirical CDFs, ``F^-1`` the quantile functions), in the feature's own units. It is
    0 for identical distributions and equals ``c`` when one is the other shifted by ``c``.

    Returns ``{"per_feature": [W_0, ..., W_{d-1}], "mean": mean_j W_j}``. Episodes need not be
    paired, but rolling both out with the same key (same reset states) compares like with like.
    """
    expert_states = _valid_states(expert_traj, "expert_traj")
    tree_states = _valid_states(tree_traj, "tree_traj")
    if expert_states.shape[1] != tree_states.shape[1]:
        raise GailjaxError(
            f"tree_traj: states have {tree_states.shape[1]} features, expert_traj "
            f"{expert_states.shape[1]}"
        )
    per_feature = [
        float(stats.wasserstein_distance(expert_states[:, j], tree_states[:, j]))
        for j in range(expert_states.shape[1])
    ]
    return {"per_feature": per_feature, "mean": float(np.mean(per_feature))}


def _valid_states(traj: Trajectories, name: str) -> np.ndarray:
    obs = np.asarray(traj.obs, dtype=np.float64)
    mask = np.asarray(traj.mask, dtype=bool)
    if obs.ndim != 3 or mask.shape != obs.shape[:2]:
        raise GailjaxError(
            f"{name}: expected obs [E, T, obs_dim] and mask [E, T], got {obs.shape} and "
            f"{mask.shape}"
        )
    states = obs[mask]
    if states.shape[0] == 0:
        raise GailjaxError(f"{name}: no valid step (mask is all False)")
    if not np.all(np.isfinite(states)):
        raise GailjaxError(f"{name}: visited states contain NaN or +-inf")
    return states
