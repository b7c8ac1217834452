"""VIPER / Q-DAgger (Bastani et al. 2018) for decision trees.

The first batch is the expert's own ``n_batch`` episodes. Each iteration then

1. resamples the aggregated data set WITH replacement to ``sample_budget`` pairs, each pair
   drawn with probability proportional to its weight
   ``w(s) = max_a Q(s, a) - min_a Q(s, a)`` (how much the choice matters there, from the
   expert's action values), and fits the tree on the resample;
2. rolls the tree out for ``n_batch`` episodes, labels every visited state with the expert's
   action and weight, and aggregates.

The returned tree is chosen among all iterations' trees by successive halving: evaluate the
remaining candidates on fresh episodes, keep the better half by mean return, repeat until one
is left.

Continuous actions: the same loop with a regression tree, the expert's deterministic action as
the label, and the weight ``w(s) = max_{a in G} Q(s, a) - min_{a in G} Q(s, a)`` from the
expert's critic over a fixed grid ``G`` of the action box (:func:`gailjax.costs.critic_spreads`):
VIPER's "how much the choice matters here", with the argmax over a finite set replaced by the
critic's range over the box. (VIPER's bound is for the 0-1 loss of a classifier; for squared
error this weighting is the analogous heuristic, not a proved bound.) An expert without a
critic is refused.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gailjax import costs as costs_lib
from gailjax import protocol
from gailjax.algorithms.base import (
    Candidate,
    Extraction,
    begin,
    extraction_from_candidates,
    fit_round,
    tree_kind,
    tree_policy,
)
from gailjax.envs import EnvSpec
from gailjax.metrics import episode_returns, label_states
from gailjax.policies import Policy
from gailjax.pruning import pruning_key
from gailjax.rollout import Dataset, rollout
from gailjax.settings import VIPERConfig


def q_gap_weights(expert, states) -> np.ndarray:
    """VIPER's sample weights ``max_a Q(s, a) - min_a Q(s, a)`` for ``states [N, obs_dim]``
    (a continuous expert: its critic's spread over the action grid)."""
    states = jnp.asarray(states, jnp.float32)
    if not expert.has_values:  # a box expert: its critic's spread (what it knows decides)
        return np.asarray(_critic_spreads_jit(expert, states))
    return np.asarray(costs_lib.action_costs(expert, states, "viper"))


_critic_spreads_jit = jax.jit(costs_lib.critic_spreads)


def resample(key, weights: np.ndarray, budget: int) -> np.ndarray:
    """``budget`` indices drawn with replacement, ``P(i) = w_i / sum(w)`` (uniform if all 0)."""
    w = jnp.asarray(weights, jnp.float32)
    w = costs_lib.sampling_weights(w, jnp.ones(w.shape, bool))
    return np.asarray(costs_lib.draw_with_replacement(key, w, budget))


def successive_halving(env: EnvSpec, candidates, key, n_episodes: int):
    """Evaluate the remaining candidates on fresh episodes, keep the better half, repeat.

    Returns the index of the winner and every candidate's most recent evaluation.
    """
    alive = list(range(len(candidates)))
    latest = {}
    round_ = 0
    while True:
        key_round = jax.random.fold_in(key, round_)
        for i in alive:
            latest[i] = episode_returns(
                env, tree_policy(env, candidates[i]), jax.random.fold_in(key_round, i), n_episodes
            )
        if len(alive) == 1:
            return alive[0], latest
        alive.sort(key=lambda i: (-latest[i].mean, i))
        alive = alive[: (len(alive) + 1) // 2]
        round_ += 1


def viper(
    env: str | EnvSpec,
    expert: Policy,
    config: VIPERConfig | None = None,
    *,
    seed: int = 0,
    **settings,
) -> Extraction:
    """VIPER with the Q-gap weights of ``expert`` (an :class:`~gailjax.policies.Expert`).

    ``config`` is a :class:`VIPERConfig` (default: its defaults); ``settings`` replace any of
    its fields.

    Long for the reason :func:`~gailjax.algorithms.aggrevate.aggrevate` is: one loop of rounds
    that share the key streams and the growing dataset, read top to bottom as the paper's.
    """
    config, env = begin(VIPERConfig, config, settings, env, expert)
    costs_lib.check_expert_for_costs(
        expert,
        env.action_space,
        "VIPER's Q-gap weights",
        critic_why="VIPER's weights (its critic's spread)",
    )
    n_batch, iterations = config.episodes_per_iteration, config.iterations
    keys = protocol.algorithm_keys(seed)
    traj = rollout(env, expert, keys.expert_data, n_batch)
    mask = np.asarray(traj.mask)
    states = [np.asarray(traj.obs)[mask]]
    labels = [np.asarray(traj.actions)[mask]]
    weights = [q_gap_weights(expert, states[0])]
    arrays_list, fitted, prunings, history = [], [], [], []
    for i in range(iterations):
        key_draw = jax.random.fold_in(keys.algorithm, i)
        key_roll = jax.random.fold_in(keys.training, i)
        all_states, all_labels = np.concatenate(states), np.concatenate(labels)
        draws = resample(key_draw, np.concatenate(weights), config.sample_budget)
        tree, arrays, pruned = fit_round(
            all_states[draws],
            all_labels[draws],
            config,
            seed,
            kind=tree_kind(env),
            env=env,
            key=pruning_key(keys.selection, i),
        )
        fitted.append(tree)
        prunings.append(pruned)
        arrays_list.append(arrays)
        history.append(
            {
                "iteration": i + 1,
                "n_pairs": len(all_states),
                "n_unique_drawn": int(np.unique(draws).size),
                "ccp_alpha": pruned.ccp_alpha,
            }
        )
        own = rollout(env, tree_policy(env, arrays), key_roll, n_batch)
        mask = np.asarray(own.mask)
        visited = np.asarray(own.obs)[mask]
        states.append(visited)
        labels.append(np.asarray(label_states(expert, own.obs))[mask])
        weights.append(q_gap_weights(expert, visited))

    best, evaluations = successive_halving(
        env, arrays_list, keys.selection, config.selection_episodes
    )
    candidates = tuple(
        Candidate(f"iteration {i + 1}", fitted[i], arrays_list[i], evaluations[i], prunings[i])
        for i in range(iterations)
    )
    data = Dataset(np.concatenate(states), np.concatenate(labels))
    return extraction_from_candidates(
        "viper",
        env.name,
        candidates,
        config={**config.to_dict(), "seed": seed},
        expert_data=data,
        history=history,
        best=best,  # by successive halving, not by the last evaluation alone
        expert_data_returns=np.asarray(traj.returns),
        action_space=env.action_space,
    )
