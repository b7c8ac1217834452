"""GAIL with decision trees: the paper's Algorithm 1, with its four options.

Per epoch (``../shared/design/ALGORITHMS.md`` spells it out; N = |tau_E|, the first 20% of each
set held out from discriminator training):

1. evaluate the tree T over ``selection_episodes``; stop early if its mean return reaches the
   expert's and its std is no larger;
2. generator pairs tau_G: T's own rollouts, episode after episode, until N pairs
   (``own_generator_trajectories``), else ``(s, T(s))`` for the states of tau_E;
3. train the discriminator D (never re-initialised) for ``disc_steps`` full-batch steps on
   ``x = [s, a (, c(s) if discriminate_with_cost)]``, expert = 1, generator = 0;
4. pool = tau_E ++ tau_G; with ``sample_with_cost``, draw 2N pairs from it with replacement,
   ``P(pair) = c(s) / sum c``; keep each pair independently with probability ``D(x)``;
5. refit T from scratch on the kept pairs (if any), pruned by ``ccp_alpha``; with ``"auto"``
   every refit's pruning is chosen on the member's own pruning episodes, all candidates of
   all members of a group in ONE batched rollout (:meth:`Group.refit`; T0 is not pruned);
6. with ``access_to_expert``, roll T out for ``n_extra_episodes`` and add every visited state
   to tau_E, labelled by the expert (the DAgger step).

The tree returned is the candidate with the highest mean evaluation return over all epochs,
the starting tree included (Follow-The-Leader).

Continuous actions: the same loop with float actions ``[action_dim]`` in the buffers, the
discriminator's action columns scaled to [-1, 1] by the action box, regression trees clipped to
the box (:func:`~gailjax.algorithms.base.tree_kind`), and ``c(s)`` the expert critic's spread
over a grid of the box (:func:`gailjax.costs.critic_spreads`, as VIPER's weights; cost
``"viper"`` only). ``split="oblique"`` fits oblique trees from the start (T0 included); a group
shares its split, so its trees stack with one projection shape.

Lockstep: :func:`gail_group` runs several configurations together (one run is a group of
one). Per epoch, everything but the scikit-learn fits runs in three jitted calls for the whole
group: a batched evaluation rollout, :func:`_train_and_accept_group` (steps 2-4, with the G
discriminators trained side by side) and :func:`_aggregate_group` (step 6). The options are
traced booleans and the buffers have fixed capacity, so after the first epoch nothing
recompiles, in this run or any later one of the same shapes. Random draws that index rows are
counter-based (:mod:`gailjax.hashing`), so a run gives the same tree alone or in a group.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from sklearn.tree import DecisionTreeClassifier

from gailjax import costs as costs_lib
from gailjax import discriminator as disc
from gailjax import envs as envs_lib
from gailjax import host, protocol, pruning, trees
from gailjax.algorithms.base import (
    Candidate,
    Extraction,
    extraction_from_candidates,
    tree_kind,
    tree_policy,
)
from gailjax.algorithms.gail_steps import (  # the epoch's steps; their names stay names here
    Flags,
    Generated,
    GroupStatics,
    accept,
    aggregate_group,
    collect_on_host,
    discriminator_inputs,
    generate,
    generator_pairs,
    train_and_accept_group,
)
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.metrics import ReturnStats, episode_returns, return_stats
from gailjax.policies import Policy, check_expert_for_env, nonfinite_message
from gailjax.pruning import tree_returns  # one batched rollout of stacked trees
from gailjax.rollout import (
    PairBuffer,
    initial_buffer,
    rollout,
    stack_members,
    unstack_members,
)
from gailjax.settings import SHARED_FIELDS, GAILConfig
from gailjax.trees import TreeArrays

GroupSpec = GroupStatics  # the old names (kept for one release)
select_group = train_and_accept_group

__all__ = [
    "Flags",
    "Generated",
    "GroupSpec",
    "GroupStatics",
    "Group",
    "Run",
    "accept",
    "aggregate_group",
    "collect_on_host",
    "disc_input_dim",
    "discriminator_inputs",
    "gail",
    "gail_group",
    "generate",
    "generator_pairs",
    "select_group",
    "train_and_accept_group",
]


def disc_input_dim(obs_dim: int, action_dim: int = 1) -> int:
    """Discriminator inputs ``[s, a, c]``: ``a`` is one column (a discrete action's index) or
    ``action_dim`` columns (a continuous action, scaled to [-1, 1] by the action box); the
    cost column is 0 unless ``discriminate_with_cost``, so every run has the same network (and
    the same initial weights for a seed) whatever its options."""
    return obs_dim + action_dim + 1


def gail(
    env: str | EnvSpec,
    expert: Policy,
    config: GAILConfig | None = None,
    *,
    seed: int = 0,
    **settings,
) -> Extraction:
    """Extract a decision tree from ``expert`` with GAIL (Algorithm 1); deterministic per seed.

    ``config`` is a :class:`GAILConfig` (default: the paper's settings); ``settings`` replace
    any of its fields (``gail(env, expert, depth=2, access_to_expert=True)``). One run is a
    lockstep group of one: :func:`gail_group` with ``[(config, seed)]``.
    """
    return gail_group(env, expert, [(GAILConfig.build(config, **settings), seed)])[0]


def gail_group(
    env: str | EnvSpec,
    expert: Policy,
    members,
    *,
    pad_depth: int | None = None,
    capacity: int | None = None,
) -> list[Extraction]:
    """Run several GAIL configurations in lockstep; one :class:`Extraction` per member.

    ``members`` is a sequence of ``(GAILConfig, seed)``. They must agree on
    :data:`SHARED_FIELDS` (these fix the shapes); depth, pruning, early stopping and the four
    options may differ. Each epoch runs as ONE batched evaluation rollout, ONE jitted
    selection (generator pairs, G discriminators trained side by side, sampling, acceptance)
    and ONE jitted aggregation for the whole group; the host then refits the members' trees.
    Each member uses only its own seed's random keys, so its result does not depend on the
    other members (up to float rounding in batched matrix products). A member that stops
    early is frozen while the others go on. Trees are compiled padded to ``pad_depth``
    (default: the deepest member), so groups of mixed depths share compiled code; likewise the
    expert buffers hold ``capacity`` rows (default: what the members need at most), so groups
    with and without ``access_to_expert`` can share it (a larger buffer gives the same results:
    draws are counter-based and the discriminator visits only valid rows).
    """
    env = envs_lib.make(env)
    members = [(c, int(s)) for c, s in members]
    configs = [c for c, _ in members]
    _check_group(configs)
    check_expert_for_env(expert, env)
    if any(c.uses_cost for c in configs):
        why = "sample_with_cost / discriminate_with_cost"
        costs_lib.check_expert_for_costs(expert, env.action_space, why, configs[0].cost)
    deepest = max(c.depth for c in configs)
    pad_depth = deepest if pad_depth is None else int(pad_depth)
    if pad_depth < deepest:
        raise GailjaxError(f"pad_depth: {pad_depth} is below the deepest member's depth")
    needed = max(c.expert_capacity(env.max_steps) for c in configs)
    capacity = needed if capacity is None else int(capacity)
    if capacity < needed:
        raise GailjaxError(f"capacity: {capacity} rows is below the {needed} the members need")
    group = Group(env, expert, GroupStatics.of(configs, capacity), Flags.of(configs), pad_depth)
    runs, state = group.start(members, capacity)
    epochs = configs[0].epochs
    for epoch in range(1, epochs + 1):
        keys = epoch_keys([r.keys for r in runs], epoch)
        group.score(runs, keys.selection, may_stop=True)
        if all(r.stopped for r in runs):
            break
        state = group.epoch(runs, state, keys, epoch)
    if not all(r.stopped for r in runs):  # the last refit's trees, scored on fresh episodes
        group.score(runs, epoch_keys([r.keys for r in runs], epochs + 1).selection)
    data = jax.tree.map(np.asarray, state.data)
    return [run.extraction(env, data, m) for m, run in enumerate(runs)]


class GroupState(NamedTuple):
    """The device side of a lockstep group, stacked over members ``[G, ...]``."""

    disc: disc.DiscState  # the discriminators (never re-initialised)
    data: PairBuffer  # tau_E of each member


@dataclasses.dataclass
class Run:
    """The host side of one member through the epochs: its tree, candidates and history."""

    config: GAILConfig
    seed: int
    keys: protocol.AlgorithmKeys
    tree: DecisionTreeClassifier  # the current tree T (a regressor for continuous actions)
    padded: TreeArrays  # T compiled to the group's pad depth
    expert_stats: ReturnStats  # the expert's selection return: the early stop's target
    expert_returns: np.ndarray  # returns of the expert episodes it starts from
    label: str = "start"
    stopped: bool = False
    candidates: list = dataclasses.field(default_factory=list)
    history: list = dataclasses.field(default_factory=list)
    kind: str = "classifier"  # the tree refitted each epoch: see tree_kind
    pruned: pruning.Pruned | None = None  # how T was pruned (ccp_alpha "auto": chosen)

    def score(self, returns, may_stop: bool) -> None:
        """T becomes a candidate with these selection returns; stop early if it matches the
        expert (mean return as high, std no larger)."""
        stats = return_stats(returns)
        arrays = trees.compile_tree(self.tree, self.config.depth)
        self.candidates.append(Candidate(self.label, self.tree, arrays, stats, self.pruned))
        target = self.expert_stats
        if may_stop and self.config.early_stop:
            self.stopped = stats.mean >= target.mean and stats.std <= target.std

    def refit_job(self, states, actions, keep, epoch: int) -> pruning.Fit | None:
        """Step 5's fit: T refitted from scratch on the kept pairs (None: none kept, T
        stays); its pruning episodes are the member's own (:func:`pruning.pruning_key`)."""
        if not keep.any():
            return None
        return pruning.Fit(
            states[keep],
            actions[keep],
            pruning.pruning_key(self.keys.selection, epoch),
            max_depth=self.config.depth,
            random_state=self.seed,
            split=self.config.split,
            kind=self.kind,
        )

    def refitted(self, pruned: pruning.Pruned, pad_depth: int) -> None:
        """T becomes the pruned refit."""
        self.tree, self.pruned = pruned.tree, pruned
        self.padded = trees.compile_tree(self.tree, pad_depth)

    def extraction(self, env: EnvSpec, data: PairBuffer, m: int) -> Extraction:
        buffer = PairBuffer(data.states[m], data.actions[m], data.count[m])
        return extraction_from_candidates(
            "gail",
            env.name,
            self.candidates,
            config={
                **self.config.to_dict(),
                "seed": self.seed,
                "stopped_early": self.stopped,
                # the early stop's target: the expert's return on selection episodes
                "expert_selection_reward": self.expert_stats.to_dict(),
            },
            expert_data=buffer.to_dataset(),
            history=self.history,
            expert_data_returns=self.expert_returns,
            action_space=env.action_space,
        )


@dataclasses.dataclass(frozen=True)
class Group:
    """What the members of a lockstep group share, and the steps of an epoch."""

    env: EnvSpec
    expert: Policy
    statics: GroupStatics
    flags: Flags
    pad_depth: int

    def start(self, members, capacity: int) -> tuple[list[Run], GroupState]:
        """Each member's starting tree T0, its expert data and its discriminator. The
        expert's selection return and the initial expert data depend only on the seed."""
        env, expert = self.env, self.expert
        first = members[0][0]
        by_seed = {}
        for _, seed in members:
            if seed in by_seed:
                continue
            keys = protocol.algorithm_keys(seed)
            stats = episode_returns(
                env, expert, jax.random.fold_in(keys.selection, 0), first.selection_episodes
            )
            traj = rollout(env, expert, keys.expert_data, first.n_expert_episodes)
            initial = initial_buffer(capacity, traj, first.pairing)
            by_seed[seed] = (keys, stats, np.asarray(traj.returns), initial)
        if first.cost == "paper_code" and self.statics.any_cost:
            _warn_about_paper_code_costs(expert, by_seed[members[0][1]][3], env)
        runs = []
        for config, seed in members:
            keys, stats, returns, _ = by_seed[seed]
            tree = _starting_tree(env, jax.random.fold_in(keys.algorithm, 0), config, seed)
            padded = trees.compile_tree(tree, self.pad_depth)
            pruned = pruning.Pruned(tree, _starting_alpha(config))
            runs.append(
                Run(
                    config,
                    seed,
                    keys,
                    tree,
                    padded,
                    stats,
                    returns,
                    kind=tree_kind(env),
                    pruned=pruned,
                )
            )
        state = GroupState(
            disc=stack_members(
                [
                    disc.init(
                        jax.random.fold_in(r.keys.algorithm, 1),
                        disc_input_dim(env.obs_dim, env.action_dim),
                    )
                    for r in runs
                ]
            ),
            data=stack_members([by_seed[seed][3] for _, seed in members]),
        )
        return runs, state

    def score(self, runs: list[Run], keys, may_stop: bool = False) -> None:
        """Step 1 for every running member: its tree's selection returns, in one batched
        rollout of the whole group."""
        members = [r.padded for r in runs]
        if self.env.on_host:  # tree_returns steps each member's episodes on the host
            keys = keys[: len(runs)]
        else:  # the keys come padded (epoch_keys): the auto pruning's program, shared
            members += [members[-1]] * (keys.shape[0] - len(runs))
        n_episodes = runs[0].config.selection_episodes
        returns = tree_returns(self.env, stack_members(members), keys, n_episodes)
        returns = np.asarray(returns)[: len(runs)]
        for run, run_returns in zip(runs, returns, strict=True):
            if not run.stopped:
                run.score(run_returns, may_stop)

    def refit(self, refits) -> None:
        """Step 5 for the members that kept pairs (``refits``: ``(run, fit)``): a fixed
        ``ccp_alpha`` prunes each fit as it is; the members with ``"auto"`` choose theirs
        together, every candidate of every member scored in ONE batched rollout."""
        auto = [(run, fit) for run, fit in refits if run.config.ccp_alpha == pruning.AUTO]
        for run, fit in refits:
            if run.config.ccp_alpha != pruning.AUTO:
                alpha = run.config.ccp_alpha
                run.refitted(pruning.Pruned(fit.tree(alpha), alpha), self.pad_depth)
        if auto:
            n_episodes = auto[0][0].config.pruning_episodes  # a shared field
            chosen = pruning.choose(self.env, [f for _, f in auto], n_episodes, self.pad_depth)
            for (run, _), pruned in zip(auto, chosen, strict=True):
                run.refitted(pruned, self.pad_depth)

    def epoch(self, runs: list[Run], state: GroupState, keys: EpochKeys, epoch: int):
        """Steps 2-6 for the running members: train and accept (one jitted call), refit
        (host), aggregate (one jitted call). Long because the three calls hand each other the
        group's stacked state in order, with the host work (collecting, fitting) between."""
        active = jnp.array([not r.stopped for r in runs])
        arrays = stack_members([r.padded for r in runs])
        collected = None
        if self.env.on_host and self.statics.any_own_generator:
            own = np.asarray(self.flags.own_generator_trajectories) & np.asarray(active)
            collected = stack_members(
                [
                    collect_on_host(self.env, r.padded, d, k, bool(o), self.statics)
                    for r, d, k, o in zip(
                        runs, unstack_members(state.data), keys.generator, own, strict=True
                    )
                ]
            )
        disc_state, pool_states, pool_actions, keep, info = train_and_accept_group(
            self.env,
            self.expert,
            arrays,
            state.disc,
            state.data,
            keys.generator,
            keys.internal,
            self.flags,
            active,
            self.statics,
            collected,
        )
        keep, pool_states, pool_actions = map(np.asarray, (keep, pool_states, pool_actions))
        info = {k: np.asarray(v) for k, v in info.items()}
        counts = np.asarray(state.data.count)
        refits = []
        for m, run in enumerate(runs):
            if run.stopped:
                continue
            run.history.append(
                {
                    "epoch": epoch,
                    "reward_before": run.candidates[-1].reward.mean,
                    "n_expert_pairs": int(counts[m]),
                    "n_kept": int(keep[m].sum()),
                    **{k: v[m].item() for k, v in info.items()},
                }
            )
            job = run.refit_job(pool_states[m], pool_actions[m], keep[m], epoch)
            if job is not None:
                refits.append((run, job))
            run.label = f"epoch {epoch}"
        self.refit(refits)
        for run, _ in refits:
            run.history[-1]["ccp_alpha"] = run.pruned.ccp_alpha
        data = state.data
        grow = self.flags.access_to_expert & active
        if bool(grow.any()):
            padded = stack_members([r.padded for r in runs])
            trajs = None
            if self.env.on_host:  # each member's episodes stepped there (a stopped one's unused)
                n = self.statics.n_extra_episodes
                trajs = stack_members(
                    [
                        host.rollout(self.env, tree_policy(self.env, r.padded), k, n)
                        for r, k in zip(runs, keys.aggregate, strict=True)
                    ]
                )
            data, unlabelled = aggregate_group(
                self.env, self.expert, padded, data, keys.aggregate, grow, self.statics, trajs
            )
            if int(unlabelled):
                raise GailjaxError(nonfinite_message(self.expert, int(unlabelled)))
        return GroupState(disc=disc_state, data=data)


class EpochKeys(NamedTuple):
    """One epoch's keys, ``[G]`` stacked over members, each from the member's own streams."""

    # the candidate's evaluation episodes (Follow-The-Leader, early stop), padded to
    # pruning.stack_size(G) with copies of the last member's (Group.score drops the copies)
    selection: jax.Array
    generator: jax.Array  # the tree's own rollouts for tau_G (training stream)
    aggregate: jax.Array  # the DAgger step's rollouts (training stream)
    internal: jax.Array  # dropout, cost draws, acceptance coins (algorithm stream)


def epoch_keys(keys, epoch: int) -> EpochKeys:
    """Epoch ``epoch``'s keys of every member (``keys``: each member's
    :class:`~gailjax.protocol.AlgorithmKeys`), in one jitted call: eager fold-ins, 8 per member
    and epoch, each dispatched alone, were a visible share of a compiled epoch."""
    names = ("selection", "training", "algorithm")
    selection, training, algorithm = (jnp.stack([getattr(k, n) for k in keys]) for n in names)
    return _epoch_keys(selection, training, algorithm, jnp.int32(epoch))


@jax.jit
def _epoch_keys(selection, training, algorithm, epoch) -> EpochKeys:
    fold = jax.vmap(jax.random.fold_in, in_axes=(0, None))
    selection = fold(selection, epoch)
    count = selection.shape[0]
    padding = jnp.repeat(selection[-1:], pruning.stack_size(count) - count, axis=0)
    return EpochKeys(
        selection=jnp.concatenate([selection, padding]),
        generator=fold(fold(training, 0), epoch),
        aggregate=fold(fold(training, 1), epoch),
        internal=fold(fold(algorithm, 2), epoch),
    )


def _check_group(configs) -> None:
    if not configs:
        raise GailjaxError("members: expected at least one (GAILConfig, seed) pair, got none")
    for c in configs:
        if not isinstance(c, GAILConfig):
            raise GailjaxTypeError(f"config: expected a GAILConfig, got {type(c).__name__}")
    for field in SHARED_FIELDS:
        values = {getattr(c, field) for c in configs}
        if len(values) > 1:
            raise GailjaxError(
                f"members: a lockstep group must share {field!r}, got {sorted(values, key=str)}; "
                "run configurations that differ in it as separate groups"
            )


def _starting_tree(env: EnvSpec, key, config: GAILConfig, seed: int):
    """T0: a tree fitted on two reset states labelled 0 and 1 (a near-random policy); with
    continuous actions, labelled the action box's two corners ``action_low``, ``action_high``.
    With ``split="oblique"`` it is an oblique tree too (the two states' one discriminant), so
    it stacks with the refits."""
    if env.on_host:
        states = host.reset_observations(env, key, 2)
    else:
        states = jax.vmap(lambda k: env.env.reset_env(k, env.params)[0])(jax.random.split(key, 2))
    return trees.fit(
        np.asarray(states, np.float32),
        env.action_space.corner_labels(),
        max_depth=config.depth,
        ccp_alpha=_starting_alpha(config),
        random_state=seed,
        split=config.split,
        kind=tree_kind(env),
    )


def _starting_alpha(config: GAILConfig) -> float:
    """T0's pruning: the config's alpha; with "auto", none (T0 is a near-random policy on two
    states, not worth choosing among its prunings)."""
    return 0.0 if config.ccp_alpha == pruning.AUTO else config.ccp_alpha


def _warn_about_paper_code_costs(expert, data: PairBuffer, env: EnvSpec) -> None:
    c = np.asarray(costs_lib.action_costs(expert, data.states, "paper_code"))[: int(data.count)]
    bad = ~np.isfinite(c)
    if bad.any():
        warnings.warn(
            f"cost='paper_code' is not finite on {bad.mean():.0%} of {env.name}'s expert "
            "states (the Q-values sum to 0 there); as sampling weights those states get 0, "
            "and if all do, sampling is uniform. cost='viper' (max Q - min Q) has no such "
            "problem.",
            stacklevel=3,
        )
