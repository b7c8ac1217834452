"""AggreVaTe (Ross & Bagnell 2014) for decision trees, with Monte-Carlo cost-to-go.

Iteration ``i`` rolls in with ``beta_i E + (1 - beta_i) T`` (DAgger's schedules, ``beta_0 = 1``)
for ``n_rollins`` episodes and picks one time ``t`` uniformly in each episode. From each
``s_t`` it tries every action ``a`` and then follows the expert to the end of the episode:

    Q(s_t, a) = r(s_t, a) + (return of the expert from the next state)

and adds ``(s_t, argmax_a Q, weight = max_a Q - min_a Q + min_weight)`` to the data set; the
tree is refit with those sample weights. Where the actions tie (a good expert recovers from
either), the label is the expert's own action; ``min_weight`` (default 1: a tie counts like a
one-reward difference) keeps those states in the fit. With the textbook ``min_weight=0`` they
weigh nothing, and on CartPole the tree then learns only from the rare states near failure and
collapses (measured: returns of 9-40 after the first iteration).

In JAX the branch is cheap: the environment state is a pytree, so the state at ``t`` is copied
once per action and all branches of all episodes run as ONE batched call of the one rollout
function. The best tree by mean return is returned.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from gailjax import protocol, trees
from gailjax.algorithms.base import (
    Extraction,
    begin,
    extraction_from_candidates,
    fit_round,
    require_discrete,
    require_jax,
    scored,
)
from gailjax.envs import EnvSpec
from gailjax.host import JAX_ONLY
from gailjax.metrics import label_states
from gailjax.policies import Policy, mixture
from gailjax.pruning import pruning_key
from gailjax.rollout import Dataset, Start, rollout, rollout_batch
from gailjax.settings import AggreVaTeConfig


def branch_returns(env: EnvSpec, expert: Policy, obs, env_states, key) -> jax.Array:
    """``Q[b, a]``: the return of taking action ``a`` in state ``b`` and then following
    ``expert`` to the end of the episode (undiscounted, time limit included); jittable.

    ``obs`` is ``[B, obs_dim]``, ``env_states`` a pytree with leaves ``[B, ...]``.
    """
    n_states, n_actions = obs.shape[0], env.n_actions
    copies = jax.tree.map(lambda x: jnp.repeat(x, n_actions, axis=0), env_states)
    actions = jnp.tile(jnp.arange(n_actions, dtype=jnp.int32), n_states)
    key_first, key_rest = jax.random.split(key)
    next_obs, next_state, reward, terminated, _ = jax.vmap(
        env.env.step_env, in_axes=(0, 0, 0, None)
    )(jax.random.split(key_first, n_states * n_actions), copies, actions, env.params)
    truncated = jax.vmap(env.env.is_truncated, in_axes=(0, None))(next_state, env.params)
    start = Start(obs=next_obs, env_state=next_state, done=terminated | truncated)
    rest = rollout_batch(env, expert, key_rest, n_states * n_actions, start=start)
    return (reward + rest.returns).reshape(n_states, n_actions)


_branch_jit = jax.jit(branch_returns)


def _at_times(env_states, t: np.ndarray):
    """Each episode's env state at its own time ``t[e]`` (leaves ``[E, T, ...] -> [E, ...]``)."""
    rows = np.arange(t.shape[0])
    return jax.tree.map(lambda leaf: leaf[rows, t], env_states)


def aggrevate(
    env: str | EnvSpec,
    expert: Policy,
    config: AggreVaTeConfig | None = None,
    *,
    seed: int = 0,
    **settings,
) -> Extraction:
    """AggreVaTe: ``iterations`` rounds of ``n_rollins`` branched states each.

    ``config`` is an :class:`AggreVaTeConfig` (default: its defaults); ``settings`` replace any
    of its fields.

    Long because one round is one sequence (roll in, branch, label, fit, score) whose keys
    are all folded from the round's index and whose data grows across rounds; cut into
    helpers, the key bookkeeping would be spread over them.
    """
    config, env = begin(AggreVaTeConfig, config, settings, env, expert)
    require_jax(env, "aggrevate", JAX_ONLY["aggrevate"])
    require_discrete(
        env,
        "aggrevate",
        "AggreVaTe branches into every action and fits a cost-sensitive classifier over them, "
        "which needs a finite set of actions",
    )
    iterations, n_rollins = config.iterations, config.n_rollins
    keys = protocol.algorithm_keys(seed)
    states, labels, weights, candidates, history = [], [], [], [], []
    tree_policy = None
    for i in range(iterations):
        key_iteration = jax.random.fold_in(keys.training, i)
        key_roll = keys.expert_data if i == 0 else jax.random.fold_in(key_iteration, 0)
        key_branch = jax.random.fold_in(key_iteration, 1)
        key_t = jax.random.fold_in(keys.algorithm, i)
        key_eval = jax.random.fold_in(keys.selection, i)
        beta_i = config.beta_at(i, iterations)
        policy = expert if tree_policy is None else mixture(expert, tree_policy, beta_i)
        traj = rollout(env, policy, key_roll, n_rollins, record_states=True)
        if i == 0:
            expert_returns = np.asarray(traj.returns)
        lengths = np.asarray(traj.lengths)
        t = np.floor(np.asarray(jax.random.uniform(key_t, (n_rollins,))) * lengths).astype(int)
        s_t = _at_times(traj.env_states, t)
        obs_t = np.asarray(traj.obs)[np.arange(n_rollins), t]
        q = np.asarray(_branch_jit(env, expert, jnp.asarray(obs_t), s_t, key_branch))
        # where actions tie (the expert recovers from either), prefer the expert's own choice
        expert_choice = np.asarray(label_states(expert, obs_t))
        tie_break = 1e-3 * (np.arange(env.n_actions)[None, :] == expert_choice[:, None])
        states.append(obs_t)
        labels.append((q + tie_break).argmax(axis=1))
        weights.append(q.max(axis=1) - q.min(axis=1) + config.min_weight)
        all_w = np.concatenate(weights)
        data = Dataset(np.concatenate(states), np.concatenate(labels).astype(np.int32))
        # all-equal outcomes everywhere carry no preference: then weigh states equally
        weight = all_w if all_w.sum() > 0 else None
        tree, arrays, pruned = fit_round(
            data.states,
            data.actions,
            config,
            seed,
            sample_weight=weight,
            env=env,
            key=pruning_key(keys.selection, i),
        )
        tree_policy = trees.as_policy(arrays)
        candidate = scored(
            env, f"iteration {i + 1}", tree, arrays, key_eval, config.selection_episodes, pruned
        )
        candidates.append(candidate)
        history.append(
            {
                "iteration": i + 1,
                "beta": beta_i,
                "n_pairs": len(data),
                "mean_weight": float(all_w.mean()),
                "reward": candidate.reward.mean,
                "ccp_alpha": pruned.ccp_alpha,
            }
        )
    return extraction_from_candidates(
        "aggrevate",
        env.name,
        candidates,
        config={**config.to_dict(), "seed": seed},
        expert_data=data,
        history=history,
        expert_data_returns=expert_returns,
        action_space=env.action_space,
    )
