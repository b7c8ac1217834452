"""Return-driven refinement: keep a tree's structure, search its thresholds (and optionally its
leaf actions) for episode return with an evolution strategy.

The search (OpenAI-style ES with antithetic sampling and rank-normalised fitness). A tree's
split ``j`` tests feature ``f_j`` against ``t_j = t0_j + s_{f_j} * z_j``: ``t0`` the extracted
thresholds, ``s_f`` the standard deviation of feature ``f`` on expert states (for an oblique
tree, of its projected feature: the weights stay, the thresholds move), so ``z`` is in units of
each feature's spread. With ``leaves=True`` each scikit-learn leaf also holds action
logits ``l`` (starting at ``LEAF_MARGIN`` on its extracted action, 0 elsewhere) and plays
``argmax l``; a regression tree's leaf (continuous actions) holds offsets ``o`` instead and
plays ``clip(v0 + (high - low) / 2 * o, low, high)``, ``v0`` its extracted action values.
Each generation ``g`` with centre ``theta`` and ``P/2`` noise vectors ``eps_i``:

    members   theta + sigma * eps_i  and  theta - sigma * eps_i          (antithetic pairs)
    fitness   F_m = mean return of member m over ``episodes`` training episodes
    ranks     u_m = rank(F_m) / (P - 1) - 1/2          (ties share their mean rank)
    gradient  g = sum_m u_m * eps_m / (P * sigma)     (eps_m = -eps_i for the mirrored member)
    step      theta <- theta + Adam(g, learning_rate)

(``sigma`` for thresholds, ``leaf_sigma`` for logits.) The result is chosen among the original,
the final centre and the best few trees by training return, on selection episodes shared by
all candidates; a candidate replaces the original only if its paired improvement there is
clear (``min_z`` standard errors), so refinement does not return a tree that was merely lucky.

The whole population (the centre too) is ONE batched rollout call per generation: a vmap over
stacked trees of :func:`gailjax.rollout.rollout_batch`, every member on the same episodes
(common random numbers: the generation's start states), so differences between members are
differences between trees.

Keys (:mod:`gailjax.protocol`): every ES episode comes from the ``training`` stream of
``seed`` and every perturbation from its ``algorithm`` stream (both under a refine-only tag),
the choice between the original tree and the best few
candidates from the ``selection`` stream, and the before/after numbers from
:func:`gailjax.protocol.evaluate_trees` (the ``evaluation`` and ``test_set`` streams): the
reported episodes are fresh for the search and for the choice. Refinement maximises return,
not agreement: the record shows fidelity before and after, which is what the better return cost
the tree as an explanation.
"""

from __future__ import annotations

import dataclasses
import zlib
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor

from gailjax import envs as envs_lib
from gailjax import protocol, spaces, trees
from gailjax.algorithms.base import Settings, setting, tree_policy
from gailjax.checks import MAX_EPISODES, MAX_ROUNDS, check_episodes, check_seed
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError, GailjaxSettingError, GailjaxTypeError
from gailjax.host import JAX_ONLY, require_jax
from gailjax.job import unpack_result
from gailjax.policies import Policy, check_expert_for_env
from gailjax.refinement.parameters import HeapLayout as HeapLayout
from gailjax.refinement.parameters import heap_layout, with_parameters
from gailjax.rollout import rollout, rollout_batch

REFINE_TAG = zlib.crc32(b"gailjax refine: training episodes")
LEAF_MARGIN = 1.0  # initial logit of a leaf's extracted action (the others start at 0)
MIN_SCALE = 1e-3  # a feature constant on expert states still gets a usable step size


class Refined(NamedTuple):
    """A refined tree, and what refinement did to its reward and fidelity.

    ``tree`` is a plain scikit-learn estimator with the original's structure and the refined
    thresholds and leaf actions (it predicts exactly as ``arrays``); ``before`` and ``after``
    are the protocol's records of the original and refined trees on the same evaluation
    episodes and test set.
    """

    tree: DecisionTreeClassifier
    arrays: trees.TreeArrays
    before: protocol.Evaluation
    after: protocol.Evaluation
    selected: str  # "original" or the candidate chosen on the selection episodes
    selection_returns: dict[str, float]  # each candidate's mean return on selection episodes
    history: tuple[dict[str, Any], ...]  # per generation: centre and population returns
    config: dict[str, Any]
    evaluated: protocol.EvaluationWithEpisodes  # the refined tree's evaluation with its episodes
    # the action space the tree acts in (a box clips a regression tree's actions to its bounds)
    action_space: Any = None

    # a NamedTuple takes no mixin: the two views of spaces.ReadsItsSpace that refine's callers read
    action_low = spaces.ReadsItsSpace.action_low
    action_high = spaces.ReadsItsSpace.action_high

    @property
    def policy(self) -> Policy:
        return trees.as_policy(self.arrays, name="refined tree", space=self.action_space)


# --- the one batched call: a stack of trees, each on the same episodes ---------------------------


def _stack_returns(env: EnvSpec, arrays, key, n_episodes: int):
    """Returns ``[M, n_episodes]`` of ``M`` stacked trees on the episodes of ``key``, and the
    episodes' start observations ``[M, n_episodes, obs_dim]``; jittable."""

    def one(tree_arrays):
        traj = rollout_batch(env, tree_policy(env, tree_arrays), key, n_episodes)
        return traj.returns, traj.obs[:, 0]

    return jax.vmap(one)(arrays)


_stack_returns_jit = jax.jit(_stack_returns, static_argnames=("n_episodes",))


# --- the search space ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Space:
    """How a parameter vector ``theta = [z (S), angles (W), logits (L * A)]`` becomes tree
    arrays: threshold offsets, rotations of oblique directions, leaf logits."""

    base: trees.TreeArrays
    split_heap: np.ndarray  # [S]
    step: np.ndarray  # [S] float32: s_{f_j}, the threshold change per unit of z_j
    leaf_owner: np.ndarray  # [2**d]
    n_leaves: int
    action_space: Any  # what a leaf's search parameters are (logits, or a box's offsets)
    leaves: bool
    rotated: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    mean: np.ndarray | None = None  # [n_features] expert-state mean (rotations only)
    cov: np.ndarray | None = None  # [n_features, n_features] expert-state covariance

    @property
    def n_angles(self) -> int:
        return len(self.rotated)

    @property
    def size(self) -> int:
        n_leaf_params = self.n_leaves * self.action_space.width if self.leaves else 0
        return len(self.split_heap) + self.n_angles + n_leaf_params

    def start(self) -> np.ndarray:
        theta = np.zeros(self.size)
        if self.leaves:
            actions = np.asarray(self.base.leaf_action)[self.first_heap_leaf]
            start = self.action_space.leaf_start(actions, LEAF_MARGIN)
            theta[len(self.split_heap) + self.n_angles :] = start.reshape(-1)
        return theta

    def stack(self, thetas: np.ndarray) -> trees.TreeArrays:
        """``M`` parameter vectors ``[M, size]`` as ``M`` stacked tree arrays."""
        m, n_split = thetas.shape[0], len(self.split_heap)
        threshold = np.tile(np.asarray(self.base.threshold, np.float32), (m, 1))
        z = thetas[:, :n_split].astype(np.float32)
        threshold[:, self.split_heap] += self.step * z
        base_action = np.asarray(self.base.leaf_action)  # int32 classes or float32 values
        leaf_action = np.tile(base_action, (m,) + (1,) * base_action.ndim)
        if self.leaves:
            params = thetas[:, n_split + self.n_angles :].reshape(m, self.n_leaves, -1)
            current = leaf_action[:, self.first_heap_leaf]
            leaf_action = self.action_space.leaf_actions(current, params)[:, self.leaf_owner]
        tiled = jax.tree.map(lambda x: jnp.tile(x, (m,) + (1,) * x.ndim), self.base)
        fields = {"threshold": threshold, "leaf_action": leaf_action}
        if self.n_angles:
            fields["proj_weight"] = self._rotate(thetas, threshold)
        return tiled.replace(**{k: jnp.asarray(v) for k, v in fields.items()})

    @property
    def first_heap_leaf(self) -> np.ndarray:
        """The first heap leaf under each scikit-learn leaf."""
        return np.array([np.argmax(self.leaf_owner == i) for i in range(self.n_leaves)])

    def _rotate(self, thetas: np.ndarray, threshold: np.ndarray) -> np.ndarray:
        """Each rotated direction turned by its angle (in the plane of its two features, in
        standardised units), rounded as the fitter rounds; the thresholds of its splits keep
        their offset from the expert mean in units of the projected spread (edited in place)."""
        base_feature = np.asarray(self.base.proj_feature)
        base_weight = np.asarray(self.base.proj_weight, np.float64)
        weight = np.tile(base_weight.astype(np.float32), (thetas.shape[0], 1, 1))
        angles = thetas[:, len(self.split_heap) : len(self.split_heap) + self.n_angles]
        split_direction = np.asarray(self.base.feature)[self.split_heap]
        for i, direction in enumerate(self.rotated):
            slots = np.flatnonzero(base_weight[direction])
            features = base_feature[direction, slots]
            sd = np.sqrt(np.diag(self.cov)[features])
            cov = self.cov[np.ix_(features, features)]
            w0 = base_weight[direction, slots]
            u0 = w0 * sd
            angle0 = np.arctan2(u0[1], u0[0])
            spread0 = np.sqrt(w0 @ cov @ w0)
            on_it = np.flatnonzero(split_direction == direction)
            heaps = self.split_heap[on_it]
            for m in range(thetas.shape[0]):
                if angles[m, i] == 0:  # unturned: exactly the fitted weights and thresholds
                    continue
                u = np.array([np.cos(angle0 + angles[m, i]), np.sin(angle0 + angles[m, i])])
                w = u / sd
                w = w / np.linalg.norm(w)
                w = np.array([trees.round_significant(x, trees.OBLIQUE_DIGITS) for x in w])
                weight[m, direction, slots] = w
                spread = np.sqrt(w @ cov @ w)
                centre0, centre = w0 @ self.mean[features], w @ self.mean[features]
                offset = (threshold[m, heaps].astype(np.float64) - centre0) / spread0
                threshold[m, heaps] = (centre + spread * offset).astype(np.float32)
        return weight


def _centred_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks scaled to ``[-1/2, 1/2]``; tied values share their mean rank (so a flat fitness
    landscape gives no step at all)."""
    order = np.argsort(x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(len(x), dtype=np.float64)
    for value in np.unique(x):
        tied = x == value
        ranks[tied] = ranks[tied].mean()
    return ranks / max(len(x) - 1, 1) - 0.5


class _Adam:
    """Adam ascent on the host (a few dozen parameters: numpy, float64, deterministic)."""

    def __init__(self, size: int, learning_rate: float, b1=0.9, b2=0.999, eps=1e-8):
        self.lr, self.b1, self.b2, self.eps = learning_rate, b1, b2, eps
        self.m, self.v, self.t = np.zeros(size), np.zeros(size), 0

    def step(self, gradient: np.ndarray) -> np.ndarray:
        self.t += 1
        self.m = self.b1 * self.m + (1 - self.b1) * gradient
        self.v = self.b2 * self.v + (1 - self.b2) * gradient**2
        m_hat = self.m / (1 - self.b1**self.t)
        v_hat = self.v / (1 - self.b2**self.t)
        return self.lr * m_hat / (np.sqrt(v_hat) + self.eps)


# --- the public function -------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True, kw_only=True)
class RefineConfig(Settings):
    """Settings of :func:`refine` (the defaults are the ones benchmarks/quality.py uses)."""

    population: int = setting(
        32,
        "perturbed trees per generation (antithetic pairs)",
        check="even",
        maximum=(MAX_EPISODES, "trees"),
    )
    generations: int = setting(
        40, "evolution-strategy generations", check="positive", maximum=(MAX_ROUNDS, "rounds")
    )
    episodes: int = setting(
        16,
        "training episodes per tree per generation",
        check="positive",
        maximum=(MAX_EPISODES, "episodes"),
    )
    sigma: float = setting(
        0.1,
        "threshold noise, in units of each feature's std on expert states",
        check="positive_number",
    )
    learning_rate: float = setting(0.03, "Adam's step size", check="positive_number")
    leaves: bool = setting(False, "also search the leaf actions", check="flag")
    leaf_sigma: float = setting(1.0, "noise on the leaf-action logits", check="positive_number")
    weights: bool = setting(False, "also turn the oblique directions", check="flag")
    weight_sigma: float = setting(0.1, "noise on the directions' angles", check="positive_number")
    n_candidates: int = setting(
        4,
        "best trees by training return to choose among",
        check="positive",
        maximum=(MAX_ROUNDS, "trees"),
    )
    selection_episodes: int = setting(
        300,
        "selection episodes per candidate (the same for every candidate)",
        check="positive",
        maximum=(MAX_EPISODES, "episodes"),
    )
    min_z: float = setting(
        1.0,
        "a candidate replaces the original only if its paired improvement exceeds min_z "
        "standard errors (0: the best mean wins)",
        check="nonnegative",
    )

    def __post_init__(self):
        super().__post_init__()
        # each generation, and the selection, is ONE batched rollout: its episodes are held
        # in memory at once, as any batch of episodes (gailjax.checks.MAX_EPISODES)
        for name, trees_, per_tree in (
            ("episodes", self.population + 1, self.episodes),
            ("selection_episodes", self.n_candidates + 2, self.selection_episodes),
        ):
            if trees_ * per_tree > MAX_EPISODES:
                raise GailjaxSettingError(
                    name,
                    f"{name}: {per_tree} for each of {trees_} trees is {trees_ * per_tree} "
                    f"episodes in one batch, more than the maximum, {MAX_EPISODES} episodes; "
                    f"use at most {MAX_EPISODES // trees_} (or fewer trees)",
                )


def refine(
    env,
    extraction_or_tree=None,
    expert: Policy | None = None,
    config: RefineConfig | None = None,
    *,
    seed: int | None = None,
    n_eval_episodes: int | None = None,
    test_set=None,
    n_test_episodes: int = 100,
    tolerance: float | None = None,
    **settings,
) -> Refined:
    """Search the thresholds (and with ``leaves=True`` the leaf actions) of a tree for return.

    ``refine(result, ...)`` refines a :class:`~gailjax.job.Result` of :func:`gailjax.extract`:
    its environment, extraction and expert, and by default its seed, evaluation episodes,
    test set and tolerance (so ``before`` repeats the result's record), as
    ``gailjax extract --refine`` does.

    Args:
      env: environment name or spec (or a Result, given alone).
      extraction_or_tree: an :class:`~gailjax.algorithms.Extraction` or a fitted scikit-learn
        tree; its structure (features, splits) is kept.
      expert: the policy the tree explains (feature scales, fidelity); default the zoo expert.
      seed: the run's seed (required unless a Result gives it): its training stream gives the
        search episodes, its selection stream the choice, its evaluation and test-set streams
        the before/after records. Pass the seed the tree was extracted with.
      population: trees per generation (even: antithetic pairs); the centre is evaluated too.
      generations: ES steps.
      episodes: training episodes per tree per generation.
      sigma: threshold perturbation size, in units of each feature's std on expert states.
      learning_rate: Adam step size on the same scale (logits too).
      leaves: also search the leaf actions.
      leaf_sigma: perturbation size of the leaf logits (``leaves=True``).
      weights: also turn the oblique directions the splits use (two features each): each by an
        angle in the plane of its features (standardised), its weights rounded as printed, its
        splits' thresholds keeping their offset from the expert mean.
      weight_sigma: perturbation size of those angles, in radians.
      n_candidates: how many of the best trees by training return (over all generations) go,
        with the final centre and the original, to selection.
      selection_episodes: episodes per candidate on the selection stream (the same episodes
        for every candidate).
      min_z: a candidate replaces the original only if its mean paired improvement on the
        selection episodes exceeds ``min_z`` standard errors (0: the best mean wins).
      n_eval_episodes: evaluation episodes for the before/after records (default 100).
      test_set: the fidelity test set (default: ``n_test_episodes`` expert episodes of the
        seed's test-set stream).
      tolerance: continuous actions: the fidelity tolerance, a fraction of the action range
        (default :data:`gailjax.metrics.DEFAULT_TOLERANCE`).
    """
    config = RefineConfig.build(config, **settings)
    extraction, result = unpack_result(env)
    if result is not None:
        if extraction_or_tree is not None:
            raise GailjaxTypeError(
                "extraction_or_tree: refine(result) takes the Result's extraction; give a "
                "Result alone, or an environment and a tree"
            )
        env, extraction_or_tree = result.env, extraction
        expert = result.expert if expert is None else expert
        seed = result.seed if seed is None else seed
        n_eval_episodes = result.n_eval_episodes if n_eval_episodes is None else n_eval_episodes
        test_set = result.evaluated.test_set if test_set is None else test_set
        tolerance = result.tolerance if tolerance is None else tolerance
    elif seed is None:
        raise GailjaxTypeError("seed: refine() needs the seed the tree was extracted with")
    n_eval_episodes = 100 if n_eval_episodes is None else n_eval_episodes
    env, expert, tree = _inputs(env, extraction_or_tree, expert)
    seed = check_seed(seed)
    n_eval_episodes = check_episodes(n_eval_episodes, "n_eval_episodes")
    pairing = getattr(extraction_or_tree, "config", {}).get("pairing", "state")
    keys = protocol.algorithm_keys(seed)
    space, scale = _search_space(env, expert, extraction_or_tree, tree, keys, config)
    theta, pool, history = _search(env, space, keys, config)
    labelled, candidates, selection_means, best = _select(env, space, theta, pool, keys, config)
    refined_tree = with_parameters(tree, jax.tree.map(lambda x: x[best], candidates))
    if test_set is None:
        test_set = protocol.expert_test_set(env, expert, seed, n_test_episodes)
    key_eval = protocol.evaluation_key(seed)
    before, after = protocol.evaluate_trees(
        env,
        expert,
        [tree, refined_tree],
        [key_eval, key_eval],  # the same episodes: a paired before/after comparison
        test_set,
        n_episodes=n_eval_episodes,
        pairing=pairing,
        **({} if tolerance is None else {"tolerance": tolerance}),
    )
    return Refined(
        tree=refined_tree,
        arrays=trees.compile_tree(refined_tree, space.base.max_depth),
        before=before.record,
        after=after.record,
        selected=labelled[best][0],
        selection_returns={
            label: float(v) for (label, _), v in zip(labelled, selection_means, strict=True)
        },
        history=tuple(history),
        config={
            "seed": seed,
            **config.to_dict(),
            "rotated_directions": [int(d) for d in space.rotated],
            "n_eval_episodes": n_eval_episodes,
            "pairing": pairing,
            "feature_scale": [float(s) for s in scale],
        },
        evaluated=after,
        action_space=env.action_space,
    )


def _inputs(env, extraction_or_tree, expert):
    """The environment, the expert (default: the zoo's) and the tree, checked together."""
    env = envs_lib.make(env)
    require_jax(env, "refine", JAX_ONLY["refine"])
    if expert is None:
        from gailjax.experts.zoo import zoo_expert

        expert = zoo_expert(env.name)
    check_expert_for_env(expert, env)
    tree = _as_tree(extraction_or_tree)
    env.action_space.check_tree(tree, env.name)
    if tree.n_features_in_ != env.obs_dim:
        raise GailjaxError(
            f"tree: fitted on {tree.n_features_in_} features, {env.name} has {env.obs_dim}"
        )
    return env, expert, tree


def _search_space(env, expert, extraction_or_tree, tree, keys, config: RefineConfig):
    """What the search moves (thresholds, and leaf actions or directions if asked), with each
    threshold's step in units of its split feature's std on the expert's states."""
    expert_states = getattr(extraction_or_tree, "expert_data", None)
    if expert_states is not None:
        expert_states = np.asarray(expert_states.states)
    else:  # a bare tree: the expert episodes every algorithm of this seed starts from
        traj = rollout(env, expert, keys.expert_data, 10)
        expert_states = np.asarray(traj.obs)[np.asarray(traj.mask)]
    base = trees.compile_tree(tree)
    # the split features' spread on expert states (an oblique tree's: its projected features)
    split_states = trees.project_states(base, expert_states).astype(np.float64)
    scale = np.maximum(split_states.std(axis=0), MIN_SCALE)
    layout = heap_layout(tree, base.max_depth)
    rotated = np.zeros(0, np.int64)
    if config.weights:
        if not trees.is_oblique(base):
            raise GailjaxError("weights: an axis-aligned tree has no oblique weights to refine")
        used = np.unique(np.asarray(base.feature)[layout.split_heap])
        two = (np.asarray(base.proj_weight) != 0).sum(axis=1) == 2
        rotated = used[two[used]]
    states64 = expert_states.astype(np.float64)
    space = _Space(
        rotated=rotated,
        mean=states64.mean(axis=0),
        cov=np.atleast_2d(np.cov(states64, rowvar=False)),
        base=base,
        split_heap=layout.split_heap,
        step=scale[np.asarray(base.feature)[layout.split_heap]].astype(np.float32),
        leaf_owner=layout.leaf_owner,
        n_leaves=len(layout.leaf_node),
        action_space=env.action_space,
        leaves=config.leaves,
    )
    if space.size == 0:
        raise GailjaxError(
            "tree: a single leaf has no threshold to refine; pass leaves=True to search its action"
        )
    return space, scale


def _search(env, space, keys, config: RefineConfig):
    """The evolution strategy: antithetic noise, rank-normalised fitness, Adam; the whole
    population rolled out as ONE batched call per generation on training-stream episodes."""
    key_search = jax.random.fold_in(keys.training, REFINE_TAG)  # the ES episodes
    key_noise = jax.random.fold_in(keys.algorithm, REFINE_TAG)  # the ES perturbations
    population = config.population
    theta = space.start()
    sigmas = np.full(space.size, float(config.sigma))
    sigmas[len(space.split_heap) :] = float(config.leaf_sigma)
    sigmas[len(space.split_heap) : len(space.split_heap) + space.n_angles] = float(
        config.weight_sigma
    )
    adam = _Adam(space.size, float(config.learning_rate))
    pool: list[tuple[float, int, np.ndarray]] = []  # (training return, order, theta)
    history = []
    for g in range(config.generations):
        noise = np.asarray(
            jax.random.normal(jax.random.fold_in(key_noise, g), (population // 2, space.size)),
            np.float64,
        )
        noise = np.concatenate([noise, -noise])
        members = np.concatenate([theta[None], theta + sigmas * noise])
        returns, _ = _stack_returns_jit(
            env, space.stack(members), jax.random.fold_in(key_search, g), config.episodes
        )
        fitness = np.asarray(returns, np.float64).mean(axis=1)
        for m in range(len(members)):
            pool.append((float(fitness[m]), len(pool), members[m].copy()))
        ranks = _centred_ranks(fitness[1:])
        gradient = ranks @ noise / (population * sigmas)
        theta = theta + adam.step(gradient)
        history.append(
            {
                "generation": g + 1,
                "centre_return": float(fitness[0]),
                "population_mean_return": float(fitness[1:].mean()),
                "population_best_return": float(fitness[1:].max()),
            }
        )
    return theta, pool, history


def _select(env, space, theta, pool, keys, config: RefineConfig):
    """The original, the final centre, and the best few by (noisy) training return, scored on
    the same selection episodes; among equal returns (at a return ceiling, many) the one
    closest to the original, then the earliest."""
    start = space.start()
    pool = sorted(pool, key=lambda p: (-p[0], float(np.sum((p[2] - start) ** 2)), p[1]))
    labelled = [("original", start), ("final centre", theta)]
    for value, order, member in pool[: config.n_candidates]:
        generation, index = divmod(order, config.population + 1)
        what = "centre" if index == 0 else f"member {index}"
        labelled.append((f"generation {generation + 1} {what} ({value:.1f})", member))
    candidates = space.stack(np.stack([t for _, t in labelled]))
    selection_returns, _ = _stack_returns_jit(
        env, candidates, keys.selection, config.selection_episodes
    )
    selection_returns = np.asarray(selection_returns, np.float64)
    best = _choose(selection_returns, config.min_z)
    return labelled, candidates, selection_returns.mean(axis=1), best


def _choose(returns: np.ndarray, min_z: float) -> int:
    """The candidate to return, from returns ``[K, E]`` on the same ``E`` selection episodes
    (row 0 the original): the best mean, if its mean paired improvement over the original is
    more than ``min_z`` standard errors of that difference; else the original. The pairing
    (same start states) removes most episode-to-episode noise; the margin guards against the
    winner's curse of taking the maximum of several noisy means."""
    means = returns.mean(axis=1)
    best = int(np.argmax(means[1:])) + 1  # the earliest on ties
    diff = returns[best] - returns[0]
    se = diff.std(ddof=1) / np.sqrt(diff.size) if diff.size > 1 else 0.0
    return best if diff.mean() > 0 and diff.mean() > min_z * se else 0


def _as_tree(extraction_or_tree) -> DecisionTreeClassifier | DecisionTreeRegressor:
    tree = getattr(extraction_or_tree, "tree", extraction_or_tree)
    if not isinstance(tree, trees.SKLEARN_TREES) or not hasattr(tree, "tree_"):
        raise GailjaxTypeError(
            "extraction_or_tree: expected an Extraction or a fitted DecisionTreeClassifier or "
            f"DecisionTreeRegressor, got {type(extraction_or_tree).__name__}"
        )
    return tree
