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
group: a batched evaluation rollout, :func:`_select_group` (steps 2-4, with the G
discriminators trained side by side) and :func:`_aggregate_group` (step 6). The options are
traced booleans and the buffers have fixed capacity, so after the first epoch nothing
recompiles, in this run or any later one of the same shapes. Random draws that index rows are
counter-based (:mod:`gailjax.hashing`), so a run gives the same tree alone or in a group.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import NamedTuple

import chex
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
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.hashing import uniform_at
from gailjax.metrics import ReturnStats, evaluate, policy_actions, return_stats
from gailjax.policies import Policy, check_expert_for_env, nonfinite_message
from gailjax.pruning import members as _members
from gailjax.pruning import tree_returns  # one batched rollout of stacked trees
from gailjax.rollout import (
    PairBuffer,
    append_pairs,
    empty_buffer,
    initial_buffer,
    paired_states,
    rollout,
    rollout_batch,
    stack_members,
)
from gailjax.settings import FLAG_FIELDS, SHARED_FIELDS, GAILConfig, GAILOptions
from gailjax.spaces import INDEX
from gailjax.trees import TreeArrays


class Flags(GAILOptions):
    """The four options of each member of a group (:class:`~gailjax.settings.GAILOptions`),
    as traced booleans ``[G]``: configurations that differ only in options share one compiled
    program."""

    __slots__ = ()

    @classmethod
    def of(cls, configs) -> Flags:
        return cls(*(jnp.array([bool(getattr(c, f)) for c in configs]) for f in FLAG_FIELDS))


@dataclasses.dataclass(frozen=True)
class GroupSpec:
    """Static part of a lockstep GAIL epoch: what the compiled programs depend on."""

    disc_steps: int
    n_extra_episodes: int
    cost: str
    pairing: str
    generator_chunk: int
    any_own_generator: bool  # compile the own-rollout generator at all
    any_cost: bool  # compute c(s) at all (it needs the expert's values)
    chunk_rows: int  # discriminator gradient chunk

    @classmethod
    def of(cls, configs, capacity: int) -> GroupSpec:
        first = configs[0]
        return cls(
            disc_steps=first.disc_steps,
            n_extra_episodes=first.n_extra_episodes,
            cost=first.cost,
            pairing=first.pairing,
            generator_chunk=first.generator_chunk,
            any_own_generator=any(c.own_generator_trajectories for c in configs),
            any_cost=any(c.uses_cost for c in configs),
            chunk_rows=disc.chunk_rows_for(capacity),
        )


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
    group = Group(env, expert, GroupSpec.of(configs, capacity), Flags.of(configs), pad_depth)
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
    spec: GroupSpec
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
            stats = evaluate(
                env, expert, jax.random.fold_in(keys.selection, 0), first.selection_episodes
            )
            traj = rollout(env, expert, keys.expert_data, first.n_expert_episodes)
            initial = initial_buffer(capacity, traj, first.pairing)
            by_seed[seed] = (keys, stats, np.asarray(traj.returns), initial)
        if first.cost == "paper_code" and self.spec.any_cost:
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
        arrays = stack_members([r.padded for r in runs])
        n_episodes = runs[0].config.selection_episodes
        returns = np.asarray(tree_returns(self.env, arrays, keys, n_episodes))
        # (a host env: tree_returns steps each member's episodes on the host)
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
        """Steps 2-6 for the running members: select (one jitted call), refit (host),
        aggregate (one jitted call)."""
        active = jnp.array([not r.stopped for r in runs])
        arrays = stack_members([r.padded for r in runs])
        collected = None
        if self.env.on_host and self.spec.any_own_generator:
            own = np.asarray(self.flags.own_generator_trajectories) & np.asarray(active)
            collected = stack_members(
                [
                    collect_on_host(self.env, r.padded, d, k, bool(o), self.spec)
                    for r, d, k, o in zip(
                        runs, _members(state.data), keys.generator, own, strict=True
                    )
                ]
            )
        disc_state, pool_states, pool_actions, keep, info = select_group(
            self.env,
            self.expert,
            arrays,
            state.disc,
            state.data,
            keys.generator,
            keys.internal,
            self.flags,
            active,
            self.spec,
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
                n = self.spec.n_extra_episodes
                trajs = stack_members(
                    [
                        host.rollout(self.env, tree_policy(self.env, r.padded), k, n)
                        for r, k in zip(runs, keys.aggregate, strict=True)
                    ]
                )
            data, unlabelled = aggregate_group(
                self.env, self.expert, padded, data, keys.aggregate, grow, self.spec, trajs
            )
            if int(unlabelled):
                raise GailjaxError(nonfinite_message(self.expert, int(unlabelled)))
        return GroupState(disc=disc_state, data=data)


class EpochKeys(NamedTuple):
    """One epoch's keys, ``[G]`` stacked over members, each from the member's own streams."""

    selection: jax.Array  # the candidate's evaluation episodes (Follow-The-Leader, early stop)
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
    return EpochKeys(
        selection=fold(selection, epoch),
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


def discriminator_inputs(
    expert, states, actions, with_cost, spec: GroupSpec, space=None, costs=None
):
    """Discriminator inputs ``[s, a, c]``: ``a`` as the action space encodes it
    (:meth:`~gailjax.spaces.Discrete.encode`: an index as a float, a box's dimensions each
    scaled to [-1, 1]; ``space`` None: an index), ``c = c(s)`` where ``with_cost`` (a traced
    bool), else 0. ``costs``: c(s) of the rows if already computed (:func:`generate` computes
    them once, for the rows in use)."""
    if spec.any_cost:
        c = costs_lib.action_costs(expert, states, spec.cost) if costs is None else costs
        cost = jnp.where(with_cost, c, 0.0)
    else:
        cost = jnp.zeros(states.shape[0], jnp.float32)
    action_columns = (INDEX if space is None else space).encode(actions)
    parts = [states, action_columns, cost[:, None]]
    return jnp.concatenate(parts, axis=1)


def generator_pairs(
    env, arrays, data: PairBuffer, key, own_generator, spec: GroupSpec, collected=None
):
    """tau_G: T's own rollouts until N pairs (episode after episode) where ``own_generator``,
    else ``(s, T(s))`` on the states of tau_E. ``collected``: T's own pairs, already collected
    (on the host, :func:`collect_on_host`), instead of the rollouts here."""
    on_expert_states = trees.predict_batch(arrays, data.states)
    on_expert_states = env.action_space.clip(on_expert_states)  # as its policy takes it
    if not spec.any_own_generator:
        return data.states, on_expert_states
    if collected is not None:
        states = jnp.where(own_generator, collected.states, data.states)
        return states, jnp.where(own_generator, collected.actions, on_expert_states)
    acting = tree_policy(env, arrays)

    def collecting(carry):
        buffer, _ = carry
        return own_generator & (buffer.count < data.count)

    def collect(carry):
        buffer, key_loop = carry
        key_loop, key_roll = jax.random.split(key_loop)
        traj = rollout_batch(env, acting, key_roll, spec.generator_chunk)
        states = paired_states(traj, spec.pairing)
        return append_pairs(buffer, states, traj.actions, traj.mask), key_loop

    buffer, _ = jax.lax.while_loop(
        collecting,
        collect,
        (
            empty_buffer(
                data.capacity, env.obs_dim, env.action_space.shape, env.action_space.dtype
            ),
            key,
        ),
    )
    states = jnp.where(own_generator, buffer.states, data.states)
    return states, jnp.where(own_generator, buffer.actions, on_expert_states)


def collect_on_host(env, arrays, data: PairBuffer, key, own_generator: bool, spec: GroupSpec):
    """:func:`generator_pairs`' loop for a host env, one member: chunks of the tree's own
    episodes, stepped on the host, drawn with the same keys, until N pairs."""
    buffer = empty_buffer(
        data.capacity, env.obs_dim, env.action_space.shape, env.action_space.dtype
    )
    acting = tree_policy(env, arrays)
    while own_generator and int(buffer.count) < int(data.count):
        key, key_roll = jax.random.split(key)
        traj = host.rollout(env, acting, key_roll, spec.generator_chunk)
        buffer = _append_jit(buffer, paired_states(traj, spec.pairing), traj.actions, traj.mask)
    return buffer


_append_jit = jax.jit(append_pairs)


class Generated(NamedTuple):
    """Step 2 of one member: tau_G and both sides' discriminator inputs, rows ``[C, ...]``."""

    states: jax.Array  # tau_G's states
    actions: jax.Array  # tau_G's actions (the tree's)
    expert_x: jax.Array  # discriminator inputs [s, a, c] of tau_E
    gen_x: jax.Array  # discriminator inputs of tau_G
    train_rows: jax.Array  # rows the discriminator trains on (valid, past the held-out 20%)
    val_rows: jax.Array  # the held-out first 20% of valid rows (only reported)
    expert_costs: jax.Array | None  # c(s) of tau_E's valid rows (0 past them); None: no costs
    gen_costs: jax.Array | None  # c(s) of tau_G's valid rows


def generate(
    env, expert, arrays, data: PairBuffer, key, flags: Flags, spec: GroupSpec, collected=None
):
    """Step 2 for one member: generator pairs and both sides' discriminator inputs
    (``collected``: see :func:`generator_pairs`)."""
    n = data.count
    n_val = (n // 5).astype(jnp.int32)  # floor(0.2 N): held out, only reported
    rows = jnp.arange(data.capacity)
    valid = rows < n
    gen_states, gen_actions = generator_pairs(
        env, arrays, data, key, flags.own_generator_trajectories, spec, collected
    )
    with_cost = flags.discriminate_with_cost
    space = env.action_space
    expert_c = gen_c = None
    if spec.any_cost:  # once per epoch, for the valid rows only (both sides have n)
        expert_c = costs_lib.action_costs_of_rows(expert, data.states, n, spec.cost)
        gen_c = costs_lib.action_costs_of_rows(expert, gen_states, n, spec.cost)
    return Generated(
        states=gen_states,
        actions=gen_actions,
        expert_x=discriminator_inputs(
            expert, data.states, data.actions, with_cost, spec, space, expert_c
        ),
        gen_x=discriminator_inputs(expert, gen_states, gen_actions, with_cost, spec, space, gen_c),
        train_rows=valid & (rows >= n_val),
        val_rows=valid & (rows < n_val),
        expert_costs=expert_c,
        gen_costs=gen_c,
    )


def accept(params, data, gen: Generated, key, sample_with_cost, spec: GroupSpec):
    """Step 4 for one member: the pool, cost sampling, and acceptance with probability D(x).

    D and c(s) are computed once, on the valid rows of tau_E and tau_G; a drawn pool row
    takes the values of the row it was drawn from. The info's accuracies come from the same
    D: on the held-out rows, and on the rows the discriminator was trained on."""
    key_draw, key_expert, key_gen, key_drawn = jax.random.split(key, 4)
    n = data.count
    rows = jnp.arange(data.capacity)
    valid = rows < n
    p_e = disc.prob_expert_of_rows(params, gen.expert_x, n)
    p_g = disc.prob_expert_of_rows(params, gen.gen_x, n)
    # acceptance coins by row (counter-based): the same for a run in any buffer size
    coins = jnp.concatenate([uniform_at(key_expert, rows), uniform_at(key_gen, rows)])
    pool_states = jnp.concatenate([data.states, gen.states])
    pool_actions = jnp.concatenate([data.actions, gen.actions])
    p_expert = jnp.concatenate([p_e, p_g])
    pool_valid = jnp.concatenate([valid, valid])
    if spec.any_cost:
        pool_costs = jnp.concatenate([gen.expert_costs, gen.gen_costs])  # valid rows' c(s)
        weights = costs_lib.sampling_weights(pool_costs, pool_valid)
        draws = costs_lib.draw_with_replacement(key_draw, weights, pool_states.shape[0])
        pool_states = jnp.where(sample_with_cost, pool_states[draws], pool_states)
        pool_actions = jnp.where(sample_with_cost, pool_actions[draws], pool_actions)
        p_expert = jnp.where(sample_with_cost, p_expert[draws], p_expert)
        draw_index = jnp.arange(pool_states.shape[0])
        pool_valid = jnp.where(sample_with_cost, draw_index < 2 * n, pool_valid)  # 2N draws
        coins = jnp.where(sample_with_cost, uniform_at(key_drawn, draw_index), coins)
    keep = pool_valid & (coins < p_expert)

    w = gen.val_rows.astype(jnp.float32)
    correct = jnp.sum(w * (p_e > 0.5)) + jnp.sum(w * (p_g < 0.5))
    trained_on = gen.train_rows.astype(jnp.float32)
    info = {
        "disc_train_accuracy": disc.accuracy(p_e, p_g, trained_on, trained_on),
        "disc_heldout_accuracy": correct / jnp.maximum(2 * w.sum(), 1.0),
        "mean_p_expert": jnp.sum(p_expert * pool_valid) / jnp.maximum(pool_valid.sum(), 1),
    }
    return pool_states, pool_actions, keep, info


def _select_group(
    env,
    expert,
    arrays,
    disc_state,
    data,
    key_gen,
    key_internal,
    flags,
    active,
    spec: GroupSpec,
    collected=None,
):
    """Steps 2-4 for a whole group: generator pairs, G discriminators trained side by side,
    cost sampling, acceptance. Members not ``active`` (stopped early) keep their state.
    ``collected`` (a host env): each member's own generator pairs, ``[G, ...]``."""
    # every member's inputs carry the group axis first (trace-time check)
    chex.assert_tree_shape_prefix(
        (arrays, disc_state, data, key_gen, key_internal, flags, active), active.shape
    )
    split = jax.vmap(lambda k: jax.random.split(k, 2))(key_internal)
    key_train, key_accept = split[:, 0], split[:, 1]
    gen = jax.vmap(lambda a, d, k, f, c: generate(env, expert, a, d, k, f, spec, c))(
        arrays, data, key_gen, flags, collected
    )
    train_rows = gen.train_rows & active[:, None]
    trained, disc_metrics = disc.train_group(
        disc_state,
        gen.expert_x,
        train_rows,
        gen.gen_x,
        train_rows,
        key_train,
        spec.disc_steps,
        spec.chunk_rows,
        with_accuracy=False,  # accept's D gives it: D once on the rows in use
    )
    disc_state = _where_member(active, trained, disc_state)
    pool_states, pool_actions, keep, info = jax.vmap(
        lambda p, d, g, k, s: accept(p, d, g, k, s, spec)
    )(disc_state.params, data, gen, key_accept, flags.sample_with_cost)
    info = {
        "disc_loss_first": disc_metrics.loss_first,
        "disc_loss_last": disc_metrics.loss_last,
        "disc_train_accuracy": info.pop("disc_train_accuracy"),  # a stopped member's: unused
        "disc_train_rows": 2 * train_rows.sum(1),  # expert + generator rows per step
        **info,
    }
    return disc_state, pool_states, pool_actions, keep & active[:, None], info


def _where_member(which, new, old):
    """Per member (leading axis): ``new`` where ``which``, else ``old``."""

    def pick(a, b):
        return jnp.where(which.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

    return jax.tree.map(pick, new, old)


def _aggregate(
    env, expert, arrays, data: PairBuffer, key, spec: GroupSpec, traj=None
) -> PairBuffer:
    """Step 6: every state the tree visits in ``n_extra_episodes``, labelled by the expert.

    The expert labels the state the pair stores: ``(s_t, E(s_t))``, or with
    ``pairing="next_state"`` ``(s_{t+1}, E(s_{t+1}))`` as the original code relabels its
    (shifted) stored states. ``traj``: those episodes, already stepped (a host env)."""
    if traj is None:
        traj = rollout_batch(env, tree_policy(env, arrays), key, spec.n_extra_episodes)
    states = paired_states(traj, spec.pairing)
    labels = policy_actions(expert, states.reshape(-1, env.obs_dim), key, env.action_space)
    labels = labels.reshape(traj.actions.shape)
    unlabelled = jnp.sum(env.action_space.missing(labels) & traj.mask)  # NaN or inf
    return append_pairs(data, states, labels, traj.mask), unlabelled


def _aggregate_group(env, expert, arrays, data, keys, grow, spec: GroupSpec, trajs=None):
    """Step 6 for the members where ``grow`` (access to the expert, still running);
    ``trajs`` (a host env): each member's episodes, ``[G, ...]``."""
    grown, unlabelled = jax.vmap(lambda a, d, k, t: _aggregate(env, expert, a, d, k, spec, t))(
        arrays, data, keys, trajs
    )
    return _where_member(grow, grown, data), jnp.sum(jnp.where(grow, unlabelled, 0))


select_group = jax.jit(_select_group, static_argnames=("spec",))
select_group.__doc__ = _select_group.__doc__
aggregate_group = jax.jit(_aggregate_group, static_argnames=("spec",))
aggregate_group.__doc__ = _aggregate_group.__doc__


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
