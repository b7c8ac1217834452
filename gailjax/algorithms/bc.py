"""Behavioural cloning: fit a tree on the (state, expert action) pairs of expert episodes (a
classifier on discrete actions, a regressor on continuous ones)."""

from __future__ import annotations

from gailjax import protocol, pruning, trees
from gailjax.algorithms.base import (
    Candidate,
    Extraction,
    begin,
    pruning_config,
    tree_kind,
)
from gailjax.envs import EnvSpec
from gailjax.policies import Policy
from gailjax.rollout import rollout, to_dataset
from gailjax.settings import BCConfig


def behavioural_cloning(
    env: str | EnvSpec,
    expert: Policy,
    config: BCConfig | None = None,
    *,
    seed: int = 0,
    **settings,
) -> Extraction:
    """Fit a depth-``depth`` tree on ``n_expert_episodes`` expert episodes.

    ``config`` is a :class:`BCConfig` (default: its defaults); ``settings`` replace any of its
    fields (``behavioural_cloning(env, expert, depth=2)``). The expert episodes come from
    ``seed``'s ``expert_data`` key (:mod:`gailjax.protocol`): the very episodes GAIL, DAgger
    and VIPER with the same seed start from. The same seed gives the same tree. With
    ``ccp_alpha="auto"`` (the default) its pruning is chosen on the selection stream's pruning
    episodes (:mod:`gailjax.pruning`); the chosen alpha is ``config["ccp_alpha_chosen"]``.
    """
    config, env = begin(BCConfig, config, settings, env, expert)
    keys = protocol.algorithm_keys(seed)
    random_state = seed if config.random_state is None else config.random_state
    traj = rollout(env, expert, keys.expert_data, config.n_expert_episodes)
    data = to_dataset(traj, pairing=config.pairing)
    pruned = pruning.fit_pruned(
        env,
        pruning.Fit(
            data.states,
            data.actions,
            pruning.pruning_key(keys.selection, 0),
            max_depth=config.depth,
            random_state=random_state,
            split=config.split,
            kind=tree_kind(env),
        ),
        config.ccp_alpha,
        config.pruning_episodes,
    )
    tree = pruned.tree
    arrays = trees.compile_tree(tree)
    candidate = Candidate(label="bc", tree=tree, arrays=arrays, pruned=pruned)
    return Extraction(
        algorithm="bc",
        env_name=env.name,
        tree=tree,
        arrays=arrays,
        candidates=(candidate,),
        n_expert_pairs=len(data),
        config={
            **config.to_dict(),
            "seed": seed,
            "random_state": random_state,
            "selected": "bc",
            **pruning_config(candidate),
        },
        expert_data=data,
        expert_data_returns=tuple(float(r) for r in traj.returns),
        action_space=env.action_space,
    )
