"""Action costs: how much it matters, in state ``s``, to take the expert's action.

Three definitions, by name, all computed from an :class:`~gailjax.policies.Expert`'s values:

- ``"viper"`` (VIPER, Bastani et al. 2018): ``c(s) = max_a Q(s, a) - min_a Q(s, a)``. Always
  >= 0 and well defined; the default.
- ``"paper_text"`` (the GAIL-DT paper's text): ``c(s) = P(a_E | s) - min_a P(a | s)`` with ``P``
  the expert's action probabilities (softmax of Q-values or logits) and ``a_E`` its action.
- ``"paper_code"`` (the GAIL-DT paper's code): ``v = Q(s, .) / sum_a Q(s, a)`` on raw Q-values,
  then ``c(s) = max_a v - min_a v``, which is ``(max_a Q - min_a Q) / |sum_a Q|``: never
  negative, also where every Q-value is negative (MountainCar and Acrobot, whose rewards are
  all -1), and unbounded where the Q-values sum to nearly zero (infinite or NaN at exactly 0;
  as a sampling weight such a state gets 0, see :func:`sampling_weights`). The discriminator
  sees it unnormalised, as at the paper's commit.

Continuous actions (an :class:`~gailjax.policies.Expert` of a box, with a critic): the analogue
of ``"viper"`` over the action box, ``c(s) = max_{a in G} Q(s, a) - min_{a in G} Q(s, a)`` on a
fixed set ``G`` of actions spread over the box (:func:`action_grid`): how much acting badly can
cost in ``s``, by the expert's own critic (:func:`critic_spreads`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gailjax.errors import GailjaxError
from gailjax.hashing import uniform_at
from gailjax.policies import Expert, Policy
from gailjax.rows import over_rows
from gailjax.settings import COST_FORMULAS


def action_cost(expert: Expert, obs: jax.Array, formula: str = "viper") -> jax.Array:
    """``c(s)`` for ONE observation; jittable (``formula`` static)."""
    if formula == "viper":
        q = expert.values(obs)
        return q.max() - q.min()
    if formula == "paper_code":
        q = expert.values(obs)
        # max(v) - min(v) with v = q / sum(q): dividing by a negative sum swaps max and min
        return (q.max() - q.min()) / jnp.abs(q.sum())
    if formula == "paper_text":
        p = expert.action_probabilities(obs)
        return p.max() - p.min()  # the expert's action is its most probable one
    raise GailjaxError(f"cost: expected one of {COST_FORMULAS}, got {formula!r}")


def action_costs(expert: Expert, states: jax.Array, formula: str = "viper") -> jax.Array:
    """``c(s)`` for a batch ``[N, obs_dim]``: the formula over the expert's action values, or
    for an expert without them (continuous actions) its critic's spread over the action grid
    (:func:`critic_spreads`, the continuous ``"viper"``: the only formula)."""
    if not expert.has_values:  # what the expert knows decides, not the kind of its actions
        check_continuous_formula(formula)
        return critic_spreads(expert, states)
    return jax.vmap(lambda s: action_cost(expert, s, formula))(states)


def action_costs_of_rows(
    expert: Expert, states: jax.Array, n_rows: jax.Array, formula: str = "viper"
) -> jax.Array:
    """:func:`action_costs` of the first ``n_rows`` rows of ``states`` ``[N, obs_dim]``
    (``n_rows`` traced: a buffer's valid rows), in whole chunks (:func:`gailjax.rows.over_rows`);
    the rows past those chunks get 0. The expert's network runs on the rows in use, not on the
    whole buffer."""
    return over_rows(lambda rows: action_costs(expert, rows, formula), states, n_rows)


def check_continuous_formula(formula: str) -> str:
    """Continuous actions have one cost: the critic's spread (``"viper"``); the paper's two
    formulas are over a finite set of action values or probabilities."""
    if formula != "viper":
        raise GailjaxError(
            f"cost: {formula!r} is defined over a finite set of actions (the expert's Q-values "
            "or action probabilities); with continuous actions use cost='viper' (the critic's "
            "spread max Q - min Q over a grid of the action box)"
        )
    return formula


def sampling_weights(costs: jax.Array, valid: jax.Array) -> jax.Array:
    """Weights proportional to the cost over the valid rows, for drawing with replacement.

    Non-positive or non-finite costs get weight 0 (they cannot be probabilities); if no valid row
    has a positive cost (e.g. an expert whose Q-values are equal everywhere), every valid row gets
    equal weight.
    """
    usable = valid & jnp.isfinite(costs) & (costs > 0)
    weights = jnp.where(usable, costs, 0.0)
    return jnp.where(weights.sum() > 0, weights, valid.astype(costs.dtype))


def draw_with_replacement(key: jax.Array, weights: jax.Array, n_draws: int) -> jax.Array:
    """``n_draws`` indices drawn i.i.d. with ``P(i) = weights[i] / sum(weights)``; jittable.

    Inverse-CDF sampling: O((n + n_draws) log n), where ``jax.random.categorical`` would draw a
    Gumbel variate for every (draw, item) pair. Zero-weight items are never drawn. Draw ``j``
    depends only on the key, ``j`` and the weights in order (not on ``n_draws`` or on
    zero-weight padding), so a run gives the same draws in a larger buffer.
    """
    cdf = jnp.cumsum(weights)
    u = uniform_at(key, jnp.arange(n_draws)).astype(cdf.dtype) * cdf[-1]
    return jnp.minimum(jnp.searchsorted(cdf, u, side="right"), weights.shape[0] - 1)


GRID_PER_DIMENSION = 11  # one action dimension: 11 evenly spaced actions, the bounds included
GRID_SAMPLES = 64  # several dimensions: the box's corners' midpoints are not enough; draw


def action_grid(expert: Expert) -> jax.Array:
    """The fixed actions ``G [K, action_dim]`` a critic's spread is taken over: evenly spaced
    for one action dimension, else ``GRID_SAMPLES`` uniform draws from a fixed key."""
    low = jnp.asarray(expert.action_low, jnp.float32)
    high = jnp.asarray(expert.action_high, jnp.float32)
    if expert.action_dim == 1:
        return jnp.linspace(low, high, GRID_PER_DIMENSION)
    unit = jax.random.uniform(jax.random.key(0), (GRID_SAMPLES, expert.action_dim))
    return low + unit * (high - low)


def critic_spreads(expert: Expert, states: jax.Array) -> jax.Array:
    """``max_{a in G} Q(s, a) - min_{a in G} Q(s, a)`` for each of ``states [N, obs_dim]``."""
    grid = action_grid(expert)

    def spread(obs):
        q = jax.vmap(lambda a: expert.q_value(obs, a))(grid)
        return q.max() - q.min()

    return jax.vmap(spread)(states)


def check_expert_has_critic(expert: Policy, why: str) -> Expert:
    if not getattr(expert, "has_critic", False):
        raise GailjaxError(
            f"expert: {why} needs the expert's critic Q(s, a), but {expert.name!r} has none; "
            "give one (critic=... in gailjax.expert_from_function / expert_from_flax / "
            "expert_from_numpy; the zoo's TD3 experts have theirs), or extract with bc or dagger"
        )
    return expert


def check_expert_has_values(expert: Policy, why: str) -> Expert:
    if not getattr(expert, "has_values", False):
        raise GailjaxError(
            f"expert: {why} needs the expert's action values, but {expert.name!r} is a plain "
            "Policy; wrap it with gailjax.expert_from_function / expert_from_flax / "
            "expert_from_numpy"
        )
    return expert


def check_expert_for_costs(
    expert: Policy, space, why: str, formula: str = "viper", critic_why: str | None = None
) -> Expert:
    """The expert can give ``c(s)`` in ``space``: the spread of Q over the space's actions
    needs the expert's action values (a discrete space) or its critic over a grid of the box
    (a box, where the formula is the critic's spread, ``"viper"``). ``critic_why`` names the
    need where it is the critic (default: ``why`` and "the critic's spread")."""
    if space.spread_from == "critic":
        check_expert_has_critic(expert, critic_why or f"{why} (the critic's spread)")
        check_continuous_formula(formula)
        return expert
    return check_expert_has_values(expert, why)
