"""Run a grid into a store, one configuration after another, resumable.

This is the reference runner: correct, resumable, and the baseline that lockstep batching
(many configurations advancing together) has to match row for row. Evaluation follows the
paper's protocol: one shared test set of 100 expert episodes per environment for fidelity, and
the selected tree's return over ``n_eval_episodes`` own episodes.
"""

from __future__ import annotations

import time

import jax
from tqdm.auto import tqdm

from gailjax import metrics
from gailjax.algorithms import GAILConfig, behavioural_cloning, gail
from gailjax.experts.zoo import zoo_expert
from gailjax.provenance import versions
from gailjax.rollout import rollout
from gailjax.sweep.grid import OPTION_NAMES, RunSpec
from gailjax.sweep.store import Store

TEST_SET_SEED = 31_337


def run_one(spec: RunSpec, expert, test_set, n_eval_episodes: int = 100, **gail_settings) -> dict:
    """Extract and evaluate one run; returns the store row (config, seed, metrics, versions)."""
    started = time.perf_counter()
    if spec.algorithm == "gail":
        config = GAILConfig(
            depth=spec.depth, **dict(zip(OPTION_NAMES, spec.options, strict=True)), **gail_settings
        )
        extraction = gail(spec.env, expert, config, seed=spec.seed)
        expert_reward = extraction.config["expert_reward"]
    elif spec.algorithm == "bc":
        # the same run index as GAIL: the same one-episode expert trajectory
        extraction = behavioural_cloning(
            spec.env, expert, depth=spec.depth, n_expert_episodes=1, seed=1000 * spec.run
        )
        expert_reward = None
    else:
        raise ValueError(f"algorithm: the sweep runs 'gail' and 'bc', got {spec.algorithm!r}")
    key = jax.random.fold_in(jax.random.key(spec.seed), 99)
    m = metrics.evaluate_policy_against_expert(
        spec.env,
        extraction.policy,
        expert,
        key,
        n_episodes=n_eval_episodes,
        expert_test_set=test_set,
    )
    # where the tree goes vs where the expert goes, from the same reset states
    key_traj = jax.random.fold_in(key, 1)
    similarity = metrics.trajectory_similarity(
        rollout(spec.env, expert, key_traj, n_eval_episodes),
        rollout(spec.env, extraction.policy, key_traj, n_eval_episodes),
    )
    if expert_reward is None:
        expert_reward = metrics.evaluate(spec.env, expert, jax.random.key(7), n_eval_episodes)
        expert_reward = expert_reward.to_dict()
    return {
        "key": spec.key,
        "config": spec.to_dict(),
        "seed": spec.seed,
        "metrics": {
            "reward_mean": m.reward.mean,
            "reward_std": m.reward.std,
            "fidelity": m.fidelity_expert_states,
            "fidelity_own_states": m.fidelity_own_states,
            "n_expert_pairs": extraction.n_expert_pairs,
            "n_leaves": extraction.arrays.n_leaves,
            "trajectory_similarity": similarity["mean"],
            "expert_reward_mean": expert_reward["mean"],
            "expert_reward_std": expert_reward["std"],
        },
        "seconds": time.perf_counter() - started,
        "versions": versions(),
    }


def run_grid(
    specs, store: Store, *, n_eval_episodes: int = 100, progress: bool = True, **gail_settings
) -> int:
    """Run every spec not yet in ``store``; returns how many ran. Safe to kill and rerun."""
    finished = store.finished_keys()
    todo = [s for s in specs if s.key not in finished]
    experts, test_sets = {}, {}
    bar = tqdm(total=len(specs), initial=len(specs) - len(todo), unit="run", disable=not progress)
    for spec in todo:
        if spec.env not in experts:
            experts[spec.env] = zoo_expert(spec.env)
            test_sets[spec.env] = rollout(
                spec.env, experts[spec.env], jax.random.key(TEST_SET_SEED), 100
            )
        row = run_one(
            spec, experts[spec.env], test_sets[spec.env], n_eval_episodes, **gail_settings
        )
        store.append(row)
        bar.update(1)
    bar.close()
    return len(todo)
