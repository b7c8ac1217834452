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
"""

from __future__ import annotations

import jax
import numpy as np

from gailjax import envs as envs_lib
from gailjax import protocol, trees
from gailjax.algorithms.base import Candidate, Extraction, extraction_from_candidates
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError
from gailjax.metrics import evaluate, label_states
from gailjax.policies import Policy, check_expert_for_env, mixture
from gailjax.rollout import Dataset, _check_positive_int, rollout

BETA_SCHEDULES = ("constant", "linear", "exponential")


def beta_schedule(schedule: str, iteration: int, iterations: int, beta: float, decay: float):
    """``beta_i`` of the schedules above (``beta_0 = 1`` always)."""
    if schedule not in BETA_SCHEDULES:
        raise GailjaxError(f"beta_schedule: expected one of {BETA_SCHEDULES}, got {schedule!r}")
    if iteration == 0:
        return 1.0
    if schedule == "constant":
        return beta
    if schedule == "linear":
        return max(0.0, 1.0 - iteration / iterations)
    return decay**iteration


def check_schedule(schedule: str, beta: float, decay: float) -> None:
    """The schedule's name, ``beta`` and ``decay`` (both in [0, 1]), checked at the boundary."""
    if schedule not in BETA_SCHEDULES:
        raise GailjaxError(f"beta_schedule: expected one of {BETA_SCHEDULES}, got {schedule!r}")
    if not 0.0 <= beta <= 1.0 or not 0.0 <= decay <= 1.0:
        raise GailjaxError(f"beta and decay must be in [0, 1], got beta={beta}, decay={decay}")


def dagger(
    env: str | EnvSpec,
    expert: Policy,
    *,
    depth: int = 3,
    iterations: int = 10,
    n_episodes: int = 10,
    beta_schedule_name: str = "exponential",
    beta: float = 0.0,
    decay: float = 0.5,
    ccp_alpha: float = trees.PAPER_CCP_ALPHA,
    split: str = "axis",
    n_eval_episodes: int = 50,
    seed: int = 0,
) -> Extraction:
    """DAgger: ``iterations`` rounds of ``n_episodes`` mixture episodes each."""
    env = envs_lib.make(env)
    check_expert_for_env(expert, env)
    depth = trees.check_depth(depth)
    split = trees.check_split(split)
    iterations = _check_positive_int(iterations, "iterations")
    n_episodes = _check_positive_int(n_episodes, "n_episodes")
    n_eval_episodes = _check_positive_int(n_eval_episodes, "n_eval_episodes")
    check_schedule(beta_schedule_name, beta, decay)
    keys = protocol.algorithm_keys(seed)
    states, labels, candidates, history = [], [], [], []
    tree_policy = None
    for i in range(iterations):
        key_roll = keys.expert_data if i == 0 else jax.random.fold_in(keys.training, i)
        key_eval = jax.random.fold_in(keys.selection, i)
        beta_i = beta_schedule(beta_schedule_name, i, iterations, beta, decay)
        policy = expert if tree_policy is None else mixture(expert, tree_policy, beta_i)
        traj = rollout(env, policy, key_roll, n_episodes)
        if i == 0:
            expert_returns = np.asarray(traj.returns)
        mask = np.asarray(traj.mask)
        visited = np.asarray(traj.obs)[mask]
        states.append(visited)
        labels.append(np.asarray(label_states(expert, traj.obs))[mask])
        data = Dataset(np.concatenate(states), np.concatenate(labels))
        tree = trees.fit(
            data.states,
            data.actions,
            max_depth=depth,
            ccp_alpha=ccp_alpha,
            random_state=seed,
            split=split,
        )
        arrays = trees.compile_tree(tree, depth)
        tree_policy = trees.as_policy(arrays)
        stats = evaluate(env, tree_policy, key_eval, n_eval_episodes)
        candidates.append(Candidate(f"iteration {i + 1}", tree, arrays, stats))
        history.append(
            {"iteration": i + 1, "beta": beta_i, "n_pairs": len(data), "reward": stats.mean}
        )
    return extraction_from_candidates(
        "dagger",
        env.name,
        candidates,
        config={
            "depth": depth,
            "iterations": iterations,
            "n_episodes": n_episodes,
            "beta_schedule": beta_schedule_name,
            "beta": beta,
            "decay": decay,
            "ccp_alpha": ccp_alpha,
            "n_eval_episodes": n_eval_episodes,
            "seed": seed,
            "split": split,
        },
        expert_data=data,
        history=history,
        expert_data_returns=expert_returns,
    )
