"""Behavioural cloning: fit a tree on the (state, expert action) pairs of expert episodes."""

from __future__ import annotations

import jax

from gailjax import envs as envs_lib
from gailjax import trees
from gailjax.algorithms.base import Candidate, Extraction
from gailjax.envs import EnvSpec
from gailjax.policies import Policy
from gailjax.rollout import _check_positive_int, as_key, rollout, to_dataset


def behavioural_cloning(
    env: str | EnvSpec,
    expert: Policy,
    *,
    depth: int = 3,
    n_expert_episodes: int = 1,
    ccp_alpha: float = trees.PAPER_CCP_ALPHA,
    pairing: str = "state",
    seed: int = 0,
) -> Extraction:
    """Fit a depth-``depth`` tree on ``n_expert_episodes`` expert episodes.

    The paper's baseline is one expert episode (``n_expert_episodes=1``) with
    ``ccp_alpha=0.013``. ``pairing="next_state"`` reproduces the original code's shifted
    ``(s_{t+1}, a_t)`` pairs. The same ``seed`` gives the same tree.
    """
    env = envs_lib.make(env)
    depth = trees.check_depth(depth)
    n_expert_episodes = _check_positive_int(n_expert_episodes, "n_expert_episodes")
    key_data = jax.random.fold_in(as_key(seed), 0)
    data = to_dataset(rollout(env, expert, key_data, n_expert_episodes), pairing=pairing)
    tree = trees.fit(
        data.states, data.actions, max_depth=depth, ccp_alpha=ccp_alpha, random_state=seed
    )
    arrays = trees.compile_tree(tree)
    return Extraction(
        algorithm="bc",
        env_name=env.name,
        tree=tree,
        arrays=arrays,
        candidates=(Candidate(label="bc", tree=tree, arrays=arrays),),
        n_expert_pairs=len(data),
        config={
            "depth": depth,
            "n_expert_episodes": n_expert_episodes,
            "ccp_alpha": ccp_alpha,
            "pairing": pairing,
            "seed": seed,
        },
        expert_data=data,
    )
