"""DAgger (Ross et al. 2011) for decision trees.

Iteration ``i`` rolls out the mixture ``beta_i E + (1 - beta_i) T_i`` (a fresh coin per step),
labels every visited state with the expert's action, adds the pairs to the data set, and refits
the tree on all of it. ``beta_0 = 1`` (the first iteration is the expert alone), then

    constant:     beta_i = beta                 (beta = 0: the tree alone after the first batch)
    linear:       beta_i = max(0, 1 - i / iterations)
    exponential:  beta_i = decay ** i

Every refitted tree is evaluated on fresh episodes of the selection stream; the one with the
best mean return is returned. The first batch is the expert's episodes of the run's
``expert_data`` key (the episodes BC with the same seed fits on), later roll-ins come from the
training stream (:mod:`gailjax.protocol`).

Continuous actions: the same loop with a regression tree (clipped to the action box) and the
expert's deterministic action as the label; the mixture's coin picks one policy's action.
"""

from __future__ import annotations

import jax
import numpy as np

from gailjax import protocol
from gailjax.algorithms.base import (
    Extraction,
    begin,
    extraction_from_candidates,
    fit_round,
    scored,
    tree_kind,
    tree_policy,
)
from gailjax.envs import EnvSpec
from gailjax.metrics import label_states
from gailjax.policies import Policy, mixture
from gailjax.pruning import pruning_key
from gailjax.rollout import Dataset, rollout
from gailjax.settings import DAggerConfig


def dagger(
    env: str | EnvSpec,
    expert: Policy,
    config: DAggerConfig | None = None,
    *,
    seed: int = 0,
    **settings,
) -> Extraction:
    """DAgger: ``iterations`` rounds of ``episodes_per_iteration`` mixture episodes each.

    ``config`` is a :class:`DAggerConfig` (default: its defaults); ``settings`` replace any of
    its fields.
    """
    config, env = begin(DAggerConfig, config, settings, env, expert)
    keys = protocol.algorithm_keys(seed)
    states, labels, candidates, history = [], [], [], []
    current = None
    for i in range(config.iterations):
        key_roll = keys.expert_data if i == 0 else jax.random.fold_in(keys.training, i)
        key_eval = jax.random.fold_in(keys.selection, i)
        beta_i = config.beta_at(i, config.iterations)
        policy = expert if current is None else mixture(expert, current, beta_i)
        traj = rollout(env, policy, key_roll, config.episodes_per_iteration)
        if i == 0:
            expert_returns = np.asarray(traj.returns)
        mask = np.asarray(traj.mask)
        visited = np.asarray(traj.obs)[mask]
        states.append(visited)
        labels.append(np.asarray(label_states(expert, traj.obs))[mask])
        data = Dataset(np.concatenate(states), np.concatenate(labels))
        tree, arrays, pruned = fit_round(
            data.states,
            data.actions,
            config,
            seed,
            kind=tree_kind(env),
            env=env,
            key=pruning_key(keys.selection, i),
        )
        current = tree_policy(env, arrays)
        candidate = scored(
            env, f"iteration {i + 1}", tree, arrays, key_eval, config.selection_episodes, pruned
        )
        candidates.append(candidate)
        history.append(
            {
                "iteration": i + 1,
                "beta": beta_i,
                "n_pairs": len(data),
                "reward": candidate.reward.mean,
                "ccp_alpha": pruned.ccp_alpha,
            }
        )
    return extraction_from_candidates(
        "dagger",
        env.name,
        candidates,
        config={**config.to_dict(), "seed": seed},
        expert_data=data,
        history=history,
        expert_data_returns=expert_returns,
        action_space=env.action_space,
    )
