"""Behavioural cloning: fit a tree on the (state, expert action) pairs of expert episodes."""

from __future__ import annotations

from gailjax import envs as envs_lib
from gailjax import protocol, trees
from gailjax.algorithms.base import Candidate, Extraction
from gailjax.envs import EnvSpec
from gailjax.policies import Policy, check_expert_for_env
from gailjax.rollout import _check_positive_int, rollout, to_dataset


def behavioural_cloning(
    env: str | EnvSpec,
    expert: Policy,
    *,
    depth: int = 3,
    n_expert_episodes: int = 1,
    ccp_alpha: float = trees.PAPER_CCP_ALPHA,
    split: str = "axis",
    pairing: str = "state",
    seed: int = 0,
    random_state: int | None = None,
) -> Extraction:
    """Fit a depth-``depth`` tree on ``n_expert_episodes`` expert episodes.

    The paper's baseline is one expert episode (``n_expert_episodes=1``) with
    ``ccp_alpha=0.013``. ``pairing="next_state"`` reproduces the original code's shifted
    ``(s_{t+1}, a_t)`` pairs. The expert episodes come from ``seed``'s ``expert_data`` key
    (:mod:`gailjax.protocol`): the very episodes GAIL, DAgger and VIPER with the same seed
    start from. ``random_state`` (default ``seed``) is scikit-learn's, so several trees can be
    fitted on the same data (the paper's 3 BC baselines). ``split="oblique"`` fits splits on
    weighted sums of two features (:func:`gailjax.trees.fit`). The same seed gives the same tree.
    """
    env = envs_lib.make(env)
    check_expert_for_env(expert, env)
    depth = trees.check_depth(depth)
    split = trees.check_split(split)
    n_expert_episodes = _check_positive_int(n_expert_episodes, "n_expert_episodes")
    keys = protocol.algorithm_keys(seed)
    random_state = seed if random_state is None else protocol.check_seed(random_state)
    traj = rollout(env, expert, keys.expert_data, n_expert_episodes)
    data = to_dataset(traj, pairing=pairing)
    tree = trees.fit(
        data.states,
        data.actions,
        max_depth=depth,
        ccp_alpha=ccp_alpha,
        random_state=random_state,
        split=split,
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
            "split": split,
            "random_state": random_state,
            "selected": "bc",
        },
        expert_data=data,
        expert_data_returns=tuple(float(r) for r in traj.returns),
    )
