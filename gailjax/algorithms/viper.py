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
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gailjax import costs as costs_lib
from gailjax import envs as envs_lib
from gailjax import protocol, trees
from gailjax.algorithms.base import Candidate, Extraction, extraction_from_candidates
from gailjax.envs import EnvSpec
from gailjax.metrics import evaluate, label_states
from gailjax.policies import Policy, check_expert_for_env
from gailjax.rollout import Dataset, _check_positive_int, rollout


def q_gap_weights(expert, states) -> np.ndarray:
    """VIPER's sample weights ``max_a Q(s, a) - min_a Q(s, a)`` for ``states [N, obs_dim]``."""
    return np.asarray(costs_lib.action_costs(expert, jnp.asarray(states, jnp.float32), "viper"))


def resample(key, weights: np.ndarray, budget: int) -> np.ndarray:
    """``budget`` indices drawn with replacement, ``P(i) = w_i / sum(w)`` (uniform if all 0)."""
    w = jnp.asarray(weights, jnp.float32)
    w = costs_lib.sampling_weights(w, jnp.ones(w.shape, bool))
    return np.asarray(costs_lib.draw_with_replacement(key, w, budget))


def successive_halving(env, candidates, key, n_episodes: int):
    """Evaluate the remaining candidates on fresh episodes, keep the better half, repeat.

    Returns the index of the winner and every candidate's most recent evaluation.
    """
    alive = list(range(len(candidates)))
    latest = {}
    round_ = 0
    while True:
        key_round = jax.random.fold_in(key, round_)
        for i in alive:
            latest[i] = evaluate(
                env, trees.as_policy(candidates[i]), jax.random.fold_in(key_round, i), n_episodes
            )
        if len(alive) == 1:
            return alive[0], latest
        alive.sort(key=lambda i: (-latest[i].mean, i))
        alive = alive[: (len(alive) + 1) // 2]
        round_ += 1


def viper(
    env: str | EnvSpec,
    expert: Policy,
    *,
    depth: int = 3,
    iterations: int = 10,
    n_batch: int = 10,
    sample_budget: int = 20_000,
    ccp_alpha: float = trees.PAPER_CCP_ALPHA,
    split: str = "axis",
    n_eval_episodes: int = 50,
    seed: int = 0,
) -> Extraction:
    """VIPER with the Q-gap weights of ``expert`` (an :class:`~gailjax.policies.Expert`)."""
    env = envs_lib.make(env)
    check_expert_for_env(expert, env)
    costs_lib.check_expert_has_values(expert, "VIPER's Q-gap weights")
    depth = trees.check_depth(depth)
    split = trees.check_split(split)
    iterations = _check_positive_int(iterations, "iterations")
    n_batch = _check_positive_int(n_batch, "n_batch")
    sample_budget = _check_positive_int(sample_budget, "sample_budget")
    n_eval_episodes = _check_positive_int(n_eval_episodes, "n_eval_episodes")
    keys = protocol.algorithm_keys(seed)
    traj = rollout(env, expert, keys.expert_data, n_batch)
    mask = np.asarray(traj.mask)
    states = [np.asarray(traj.obs)[mask]]
    labels = [np.asarray(traj.actions)[mask]]
    weights = [q_gap_weights(expert, states[0])]
    arrays_list, fitted, history = [], [], []
    for i in range(iterations):
        key_draw = jax.random.fold_in(keys.algorithm, i)
        key_roll = jax.random.fold_in(keys.training, i)
        all_states, all_labels = np.concatenate(states), np.concatenate(labels)
        draws = resample(key_draw, np.concatenate(weights), sample_budget)
        tree = trees.fit(
            all_states[draws],
            all_labels[draws],
            max_depth=depth,
            ccp_alpha=ccp_alpha,
            random_state=seed,
            split=split,
        )
        arrays = trees.compile_tree(tree, depth)
        fitted.append(tree)
        arrays_list.append(arrays)
        history.append(
            {
                "iteration": i + 1,
                "n_pairs": len(all_states),
                "n_unique_drawn": int(np.unique(draws).size),
            }
        )
        own = rollout(env, trees.as_policy(arrays), key_roll, n_batch)
        mask = np.asarray(own.mask)
        visited = np.asarray(own.obs)[mask]
        states.append(visited)
        labels.append(np.asarray(label_states(expert, own.obs))[mask])
        weights.append(q_gap_weights(expert, visited))

    best, evaluations = successive_halving(env, arrays_list, keys.selection, n_eval_episodes)
    candidates = tuple(
        Candidate(f"iteration {i + 1}", fitted[i], arrays_list[i], evaluations[i])
        for i in range(iterations)
    )
    data = Dataset(np.concatenate(states), np.concatenate(labels))
    return extraction_from_candidates(
        "viper",
        env.name,
        candidates,
        config={
            "depth": depth,
            "iterations": iterations,
            "n_batch": n_batch,
            "sample_budget": sample_budget,
            "ccp_alpha": ccp_alpha,
            "n_eval_episodes": n_eval_episodes,
            "seed": seed,
            "split": split,
        },
        expert_data=data,
        history=history,
        best=best,  # by successive halving, not by the last evaluation alone
        expert_data_returns=np.asarray(traj.returns),
    )
