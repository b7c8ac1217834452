"""Pruning: no split that changes nothing, and cost-complexity pruning chosen by measurement.

Merging. A fitted scikit-learn tree may split a node into two leaves with the same action (the
split lowers the impurity, not the decisions). :func:`merge_same_leaves` merges such sibling
leaves bottom-up until none is left (a classifier's leaves with the same predicted class, a
regressor's with equal values), so every rule, leaf count, drawing and export shows the tree's
real decisions; the merged tree predicts exactly as before on every input. :func:`gailjax.trees.fit`
merges after every fit.

Pruning chosen, not guessed (``ccp_alpha="auto"``, the default of every extractor). The
unpruned tree's cost-complexity pruning path (scikit-learn's ``cost_complexity_pruning_path``)
gives one pruned tree per alpha; after merging, trees that came out the same are kept once.
Every candidate is compiled at the configured depth (one padded shape), and ONE batched rollout
of the stacked candidates (:func:`tree_returns`, the rollout GAIL's lockstep group scores with)
scores them all on the same ``pruning_episodes`` episodes of the selection stream, from a key no
other use shares (:func:`pruning_key`). The highest mean return wins; ties go to fewer leaves
(then to the larger alpha). The same seed gives the same tree; the chosen alpha refits it:
``trees.fit(..., ccp_alpha=chosen)`` is the chosen tree.

A float ``ccp_alpha`` prunes every fit with that alpha, as before (the paper: 0.013, in
squared action units for a regression tree, where it prunes almost everything).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import zlib
from typing import Any, NamedTuple

import jax
import numpy as np
from sklearn.tree import DecisionTreeRegressor
from sklearn.tree._tree import ccp_pruning_path

from gailjax import trees
from gailjax.envs import EnvSpec
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.rollout import rollout_batch, stack_members, unstack_members
from gailjax.settings import AUTO_PRUNING as AUTO
from gailjax.settings import check_ccp_alpha as check_ccp_alpha
from gailjax.trees.fit import fit_unmerged
from gailjax.trees.io import estimator_from_state, estimator_state

# the selection stream's sub-stream of the pruning episodes: fold_in(selection, TAG), a
# constant above any episode index or round number, so no other selection use shares it
PRUNING_TAG = zlib.crc32(b"gailjax pruning: selection")
# the smallest stack of trees one batched rollout scores (:func:`padded_tree_returns`): the
# auto pruning's candidates (2-8 for a depth-3 fit) and GAIL's group scores share its program;
# the padding costs ~2 ms a call (50 episodes, 2 cores), a program's tracing ~0.3 s a process
MIN_STACK = 8


# --- merging sibling leaves that decide the same ----------------------------------------------


def merge_same_leaves(tree):
    """A new fitted estimator: ``tree`` (a classifier, a regressor, or their oblique kinds,
    whose projection it keeps) with every split whose two children are leaves of the same
    action merged into one leaf, bottom-up until none is left. It predicts exactly as
    ``tree`` on every input. A tree with nothing to merge is returned as it is."""
    if not isinstance(tree, trees.SKLEARN_TREES) or not hasattr(tree, "tree_"):
        raise GailjaxTypeError(
            "tree: expected a fitted DecisionTreeClassifier or DecisionTreeRegressor, got "
            f"{type(tree).__name__}"
        )
    t = tree.tree_
    regressor = isinstance(tree, DecisionTreeRegressor)
    left, right = t.children_left, t.children_right
    decision = t.value[:, :, 0] if regressor else np.argmax(t.value[:, 0, :], axis=1)
    # parents before children (depth-first), so the reversed order visits children first
    order, stack = [], [0]
    while stack:
        node = stack.pop()
        order.append(node)
        if left[node] != -1:
            stack += [left[node], right[node]]
    now_leaf = left == -1
    owner = {}  # a merged split -> the original leaf whose decision it now carries
    for node in reversed(order):
        if now_leaf[node]:
            continue
        a, b = owner.get(left[node], left[node]), owner.get(right[node], right[node])
        if (
            now_leaf[left[node]]
            and now_leaf[right[node]]
            and np.array_equal(decision[a], decision[b])
        ):
            now_leaf[node] = True
            owner[node] = a
    if not owner:
        return tree
    return _rebuild(tree, now_leaf, owner, regressor)


def _rebuild(tree, now_leaf: np.ndarray, owner_of: dict, regressor: bool):
    """``tree`` with the nodes in ``now_leaf`` as its leaves (their subtrees dropped), nodes
    renumbered depth-first as scikit-learn numbers them, through the estimator's checked JSON
    state (the tree file's estimator part: no compiled arrays to keep in step)."""
    data = estimator_state(tree)
    t = tree.tree_
    nodes = data["nodes"]
    values = np.asarray(data["values"], np.float64)
    keep, stack = [], [0]  # depth-first, left before right: scikit-learn's order
    while stack:
        node = stack.pop()
        keep.append(node)
        if not now_leaf[node]:
            stack += [t.children_right[node], t.children_left[node]]
    new_id = {old: new for new, old in enumerate(keep)}
    out_nodes = {name: [column[old] for old in keep] for name, column in nodes.items()}
    out_values = values[keep].copy()
    for new, old in enumerate(keep):
        if now_leaf[old]:
            out_nodes["left_child"][new] = -1
            out_nodes["right_child"][new] = -1
            if t.children_left[old] != -1:  # a merged split: a leaf now
                out_nodes["feature"][new] = -2
                out_nodes["threshold"][new] = -2.0
                out_values[new] = _merged_value(values, old, owner_of[old], regressor)
        else:
            out_nodes["left_child"][new] = new_id[t.children_left[old]]
            out_nodes["right_child"][new] = new_id[t.children_right[old]]
    data["nodes"] = out_nodes
    data["values"] = out_values.tolist()
    data["max_depth"] = _depth(out_nodes["left_child"], out_nodes["right_child"])
    return estimator_from_state(data, _bad)


def _bad(why: str) -> GailjaxError:
    return GailjaxError(f"merge_same_leaves: the merged tree is not a valid tree ({why})")


def _merged_value(values: np.ndarray, node: int, owner: int, regressor: bool) -> np.ndarray:
    """The value of a merged split: a regressor's leaves' value, exactly; a classifier's own
    class distribution (the fit's statistics) where its argmax is the leaves' class, else the
    leaves' distribution."""
    if regressor:
        return values[owner]
    if np.argmax(values[node]) == np.argmax(values[owner]):
        return values[node]
    return values[owner]


def _depth(left, right) -> int:
    depth, level = 0, [0]
    while True:
        splits = [n for n in level if left[n] != -1]
        if not splits:
            return depth
        level = [c for n in splits for c in (left[n], right[n])]
        depth += 1


def same_action_siblings(tree) -> int:
    """The number of splits of ``tree`` whose two children are leaves of the same action
    (0 for a tree :func:`merge_same_leaves` returned)."""
    t = tree.tree_
    if isinstance(tree, DecisionTreeRegressor):
        decision = t.value[:, :, 0]
    else:
        decision = np.argmax(t.value[:, 0, :], axis=1)
    count = 0
    for node in range(t.node_count):
        a, b = t.children_left[node], t.children_right[node]
        if a != -1 and t.children_left[a] == -1 and t.children_left[b] == -1:
            count += bool(np.array_equal(decision[a], decision[b]))
    return count


# --- choosing the pruning on selection episodes -----------------------------------------------


def pruning_key(selection: jax.Array, index: int = 0) -> jax.Array:
    """The key of the pruning episodes of fit ``index`` (a round, an epoch) of a run whose
    selection stream is ``selection``: a sub-stream of it no other use shares."""
    return jax.random.fold_in(jax.random.fold_in(selection, PRUNING_TAG), int(index))


def _tree_returns(env: EnvSpec, arrays, keys, n_episodes: int):
    """Episode returns ``[G, n_episodes]`` of G stacked trees: one batched rollout."""

    def returns(tree_arrays, key):
        return rollout_batch(env, _policy(env, tree_arrays), key, n_episodes).returns

    return jax.vmap(returns)(arrays, keys)


_tree_returns_jit = jax.jit(_tree_returns, static_argnames=("n_episodes",))


def tree_returns(env: EnvSpec, arrays, keys, n_episodes: int):
    """Episode returns ``[G, n_episodes]`` of G stacked compiled trees (``keys``: ``[G]``), in
    one compiled rollout (GAIL's lockstep group scores its members with it, the auto pruning
    its candidates); on a host env, each member's episodes are stepped there."""
    if not env.on_host:
        return _tree_returns_jit(env, arrays, keys, n_episodes)
    from gailjax import host

    return np.stack(
        [
            np.asarray(host.rollout(env, _policy(env, a), k, n_episodes).returns)
            for a, k in zip(unstack_members(arrays), keys, strict=True)
        ]
    )


def stack_size(count: int) -> int:
    """The stack :func:`padded_tree_returns` scores ``count`` trees in: at least
    :data:`MIN_STACK`, else the next power of two, so few shapes (programs) are traced."""
    return max(MIN_STACK, 1 << max(0, math.ceil(math.log2(count))))


def padded_tree_returns(env: EnvSpec, arrays: list, keys: list, n_episodes: int) -> np.ndarray:
    """:func:`tree_returns` of a list of compiled trees (``keys``: one each), stacked padded
    to :func:`stack_size` with copies of the last one, which are dropped from the result: the
    members of a vmapped rollout are independent, so each tree's returns are the same in any
    stack, and every small stack shares one program (one trace and lowering per process)."""
    count = len(arrays)
    size = stack_size(count) if not env.on_host else count  # the host steps each one anyway
    arrays = list(arrays) + [arrays[-1]] * (size - count)
    keys = list(keys) + [keys[-1]] * (size - count)
    returns = tree_returns(env, stack_members(arrays), stack_members(keys), n_episodes)
    return np.asarray(returns)[:count]


def _policy(env: EnvSpec, tree_arrays):
    return trees.as_policy(tree_arrays, space=env.action_space)


class Fit(NamedTuple):
    """One fit whose pruning is to be chosen: the data and settings of :func:`trees.fit`, and
    the key of its pruning episodes (:func:`pruning_key`)."""

    states: Any
    actions: Any
    key: jax.Array
    max_depth: int
    random_state: int = 0
    sample_weight: Any = None
    split: str = "axis"
    kind: str = "classifier"

    def tree(self, ccp_alpha: float):
        return trees.fit(**self._settings(ccp_alpha))

    def unmerged(self):
        """The unpruned fit as scikit-learn made it (before the same-leaf merge)."""
        return fit_unmerged(**self._settings(0.0))

    def _settings(self, ccp_alpha: float) -> dict:
        return dict(
            states=self.states,
            actions=self.actions,
            max_depth=self.max_depth,
            ccp_alpha=ccp_alpha,
            sample_weight=self.sample_weight,
            random_state=self.random_state,
            split=self.split,
            kind=self.kind,
        )


def pruning_path(unmerged) -> np.ndarray:
    """The distinct alphas of an unpruned fitted tree's cost-complexity pruning path
    (scikit-learn's ``cost_complexity_pruning_path`` without its refit: the path of the tree
    itself, on the projected features for an oblique tree, the features its splits test)."""
    path = ccp_pruning_path(unmerged.tree_)
    alphas = np.maximum(np.asarray(path["ccp_alphas"], np.float64), 0.0)  # -0.0, 1e-17 noise
    return np.unique(alphas)


def prune_fitted(unmerged, ccp_alpha: float):
    """``unmerged`` (an unpruned fit, before the merge) pruned by ``ccp_alpha`` and merged:
    the tree ``trees.fit(..., ccp_alpha=ccp_alpha)`` gives on the same data, without refitting.
    scikit-learn's fit grows the unpruned tree and prunes it afterwards (``_prune_tree``);
    this runs that same pruning on a copy, so one fit serves every alpha of the path (a test
    holds it to the refit, node for node)."""
    tree = copy.deepcopy(unmerged)
    if ccp_alpha > 0.0:
        tree.ccp_alpha = float(ccp_alpha)
        features_in = tree.n_features_in_  # an oblique tree's raw width; its tree_ has its own
        tree.n_features_in_ = tree.tree_.n_features
        tree._prune_tree()
        tree.n_features_in_ = features_in
    return merge_same_leaves(tree)


@dataclasses.dataclass(frozen=True)
class Pruned:
    """A fit with its pruning: the tree, the alpha it was fitted with, and (auto) every
    candidate alpha with its leaves and mean return on the pruning episodes."""

    tree: Any
    ccp_alpha: float
    candidates: tuple[dict, ...] = ()

    def to_dict(self) -> dict:
        return {"ccp_alpha": self.ccp_alpha, "candidates": list(self.candidates)}


def choose(env: EnvSpec, fits, n_episodes: int, pad_depth: int | None = None) -> list[Pruned]:
    """For each of ``fits``, the pruning of its path with the best mean return on its pruning
    episodes (ties: fewer leaves, then the larger alpha). Every candidate of every fit is
    compiled padded to ``pad_depth`` (default: the deepest fit) and ALL are scored in one
    batched rollout, the stack padded (:func:`padded_tree_returns`) so few shapes compile."""
    fits = list(fits)
    if not fits:
        return []
    pad_depth = max(f.max_depth for f in fits) if pad_depth is None else int(pad_depth)
    per_fit = []  # [(alpha, tree, arrays)] of each fit, duplicates removed
    for f in fits:
        unmerged = f.unmerged()
        seen, kept = set(), []
        for alpha in pruning_path(unmerged):
            tree = prune_fitted(unmerged, float(alpha))
            arrays = trees.compile_tree(tree, pad_depth)
            identity = _identity(arrays)
            if identity not in seen:
                seen.add(identity)
                kept.append((float(alpha), tree, arrays))
        per_fit.append(kept)
    stacked = [arrays for kept in per_fit for _, _, arrays in kept]
    keys = [f.key for f, kept in zip(fits, per_fit, strict=True) for _ in kept]
    returns = padded_tree_returns(env, stacked, keys, n_episodes).astype(np.float64)
    means = returns.mean(axis=1)
    out, at = [], 0
    for kept in per_fit:
        rows = []
        for alpha, tree, _ in kept:
            rows.append(
                {"ccp_alpha": alpha, "n_leaves": int(tree.get_n_leaves()), "reward": means[at]}
            )
            at += 1
        best = max(range(len(kept)), key=lambda i: (rows[i]["reward"], -rows[i]["n_leaves"], i))
        out.append(Pruned(kept[best][1], kept[best][0], tuple(_plain(r) for r in rows)))
    return out


def fit_pruned(
    env: EnvSpec, fit: Fit, ccp_alpha, n_episodes: int, pad_depth: int | None = None
) -> Pruned:
    """``fit`` pruned by ``ccp_alpha``: a float alpha's tree, or (``"auto"``) the choice of
    :func:`choose`."""
    if ccp_alpha == AUTO:
        return choose(env, [fit], n_episodes, pad_depth)[0]
    return Pruned(fit.tree(float(ccp_alpha)), float(ccp_alpha))


def _identity(arrays) -> bytes:
    """The bytes that make a compiled tree what it decides."""
    parts = [arrays.feature, arrays.threshold, arrays.is_split, arrays.leaf_action]
    if arrays.proj_weight is not None:
        parts += [arrays.proj_feature, arrays.proj_weight]
    return b"|".join(np.asarray(p).tobytes() for p in parts)


def _plain(row: dict) -> dict:
    return {k: (float(v) if isinstance(v, np.floating) else v) for k, v in row.items()}


def describe(ccp_alpha, chosen) -> str:
    """``"auto -> 0.0042"`` (the chosen alpha) or the fixed alpha, for printing."""
    if ccp_alpha == AUTO:
        return f"auto -> {chosen:.4g}" if chosen is not None else "auto"
    return f"{float(ccp_alpha):g}"
