"""Fitting: scikit-learn trees on (state, action) pairs, checked, axis-aligned or oblique.

``fit`` makes a ``DecisionTreeClassifier`` (discrete actions) or ``DecisionTreeRegressor``
(continuous actions), or their oblique forms (:class:`ObliqueTreeClassifier`,
:class:`ObliqueTreeRegressor`), whose splits test weighted sums of a few features: a
projection (:func:`project_states`) in front of a plain scikit-learn tree.
"""

from __future__ import annotations

import numpy as np
from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor

from gailjax.checks import check_depth, check_states
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.settings import PAPER_CCP_ALPHA as PAPER_CCP_ALPHA
from gailjax.settings import SPLITS
from gailjax.trees.arrays import KINDS, is_oblique, projection

MAX_FEATURES_PER_SPLIT = 2
OBLIQUE_DIGITS = 2  # significant digits of an oblique split's weights


def fit(
    states,
    actions,
    *,
    max_depth: int,
    ccp_alpha: float = PAPER_CCP_ALPHA,
    sample_weight=None,
    random_state: int = 0,
    split: str = "axis",
    max_features_per_split: int = MAX_FEATURES_PER_SPLIT,
    kind: str = "classifier",
) -> DecisionTreeClassifier | DecisionTreeRegressor:
    """Fit a scikit-learn tree on (state, action) pairs, with checks: a
    ``DecisionTreeClassifier`` on discrete actions or (``kind="regressor"``) a
    ``DecisionTreeRegressor`` on continuous ones (squared error; one output per action
    dimension).

    Args:
      states: ``[N, obs_dim]`` finite floats.
      actions: ``[N]`` integer actions; for a regressor ``[N]`` or ``[N, action_dim]`` finite
        floats.
      max_depth: maximum depth (>= 1).
      ccp_alpha: minimal cost-complexity pruning (the paper uses 0.013).
      sample_weight: optional ``[N]`` non-negative weights, not all zero.
      random_state: the seed for scikit-learn's feature permutation (ties between splits).
      split: ``"axis"`` (each split tests one feature) or ``"oblique"`` (a weighted sum of at
        most ``max_features_per_split`` features: an :class:`ObliqueTreeClassifier`, or for a
        regressor an :class:`ObliqueTreeRegressor`).
      kind: ``"classifier"`` (discrete actions) or ``"regressor"`` (continuous actions).
    """
    tree = fit_unmerged(
        states,
        actions,
        max_depth=max_depth,
        ccp_alpha=ccp_alpha,
        sample_weight=sample_weight,
        random_state=random_state,
        split=split,
        max_features_per_split=max_features_per_split,
        kind=kind,
    )
    from gailjax.pruning import merge_same_leaves  # (it reads the trees package)

    return merge_same_leaves(tree)  # no split that changes nothing: see gailjax.pruning


def fit_unmerged(
    states,
    actions,
    *,
    max_depth: int,
    ccp_alpha: float = PAPER_CCP_ALPHA,
    sample_weight=None,
    random_state: int = 0,
    split: str = "axis",
    max_features_per_split: int = MAX_FEATURES_PER_SPLIT,
    kind: str = "classifier",
):
    """:func:`fit` before its same-leaf merge: scikit-learn's tree as it fitted it (the auto
    pruning prunes it by each alpha of its path, :func:`gailjax.pruning.prune_fitted`)."""
    if kind not in KINDS:
        raise GailjaxError(f"kind: expected one of {KINDS}, got {kind!r}")
    max_depth = check_depth(max_depth)
    states = check_states(states, name="states")
    if states.shape[0] == 0:
        raise GailjaxError(
            "states: the data set is empty; a tree needs at least one (state, action)"
        )
    actions = np.asarray(actions)
    if kind == "regressor":
        actions = _check_continuous_actions(actions, states.shape[0])
    elif actions.ndim != 1 or actions.shape[0] != states.shape[0]:
        raise GailjaxError(
            f"actions: expected shape ({states.shape[0]},) to match states {states.shape}, "
            f"got {actions.shape}"
        )
    elif not np.issubdtype(actions.dtype, np.integer):
        if not np.all(np.isfinite(actions)) or np.any(actions != np.round(actions)):
            raise GailjaxError(
                f"actions: expected integer action indices, got dtype {actions.dtype}"
            )
        actions = actions.astype(np.int64)
    if sample_weight is not None:
        sample_weight = np.asarray(sample_weight, dtype=np.float64)
        if sample_weight.shape != actions.shape[:1]:
            raise GailjaxError(
                f"sample_weight: expected shape {actions.shape[:1]}, got {sample_weight.shape}"
            )
        if not np.all(np.isfinite(sample_weight)) or np.any(sample_weight < 0):
            raise GailjaxError("sample_weight: weights must be finite and >= 0")
        if sample_weight.sum() <= 0:
            raise GailjaxError("sample_weight: all weights are zero; nothing to fit")
    if isinstance(ccp_alpha, str) or not np.isfinite(ccp_alpha) or ccp_alpha < 0:
        raise GailjaxError(f"ccp_alpha: expected a finite value >= 0, got {ccp_alpha!r}")
    split = check_split(split)
    if split == "oblique-node":
        if max_depth > NODE_MAX_DEPTH:
            raise GailjaxError(
                f"max_depth: split='oblique-node' computes directions at every split, for trees "
                f"of depth <= {NODE_MAX_DEPTH} (rules stay readable); got {max_depth}"
            )
        oblique_class = ObliqueTreeRegressor if kind == "regressor" else ObliqueTreeClassifier
        oblique = oblique_class(
            max_depth=max_depth, ccp_alpha=float(ccp_alpha), random_state=random_state
        )
        projection = node_directions(
            states,
            actions,
            sample_weight,
            max_depth=max_depth,
            kind=kind,
            random_state=random_state,
        )
        tree = oblique.fit(states, actions, sample_weight=sample_weight, projection=projection)
    elif split == "oblique":
        k = max_features_per_split
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= 3:
            raise GailjaxError(
                f"max_features_per_split: expected 1, 2 or 3 (rules stay readable), got {k!r}"
            )
        k = min(int(k), states.shape[1])
        oblique_class = ObliqueTreeRegressor if kind == "regressor" else ObliqueTreeClassifier
        oblique = oblique_class(
            max_depth=max_depth, ccp_alpha=float(ccp_alpha), random_state=random_state
        )
        projection = oblique_directions(states, actions, sample_weight, k, kind=kind)
        tree = oblique.fit(states, actions, sample_weight=sample_weight, projection=projection)
    else:
        estimator = DecisionTreeRegressor if kind == "regressor" else DecisionTreeClassifier
        tree = estimator(max_depth=max_depth, ccp_alpha=float(ccp_alpha), random_state=random_state)
        tree = tree.fit(states, actions, sample_weight=sample_weight)
    return tree


def check_split(split) -> str:
    if split not in SPLITS:
        raise GailjaxError(f"split: expected one of {SPLITS}, got {split!r}")
    return split


def _check_continuous_actions(actions: np.ndarray, n_states: int) -> np.ndarray:
    if actions.ndim not in (1, 2) or actions.shape[0] != n_states:
        raise GailjaxError(
            f"actions: expected shape ({n_states},) or ({n_states}, action_dim) to match the "
            f"{n_states} states, got {actions.shape}"
        )
    if actions.dtype == bool or not np.issubdtype(actions.dtype, np.number):
        raise GailjaxTypeError(f"actions: expected continuous (float) actions, got {actions.dtype}")
    actions = actions.astype(np.float64)
    if not np.all(np.isfinite(actions)):
        raise GailjaxError("actions: contains NaN or inf; continuous actions must be finite")
    return actions


# --- oblique splits: a projection in front of the same walk ---------------------------------------
#
# An oblique tree is a scikit-learn tree fitted on projected features ``z = P x``, where each row
# of ``P`` (a *direction*) weighs at most ``max_features_per_split`` features. The first rows
# are the identity (axis-aligned splits stay possible); the others are, for every combination
# of that many features, the first linear discriminant of the (state, action) data on those
# features alone (a per-tree set of directions). Each direction is scaled to unit length in the
# features' own units and its weights ROUNDED to ``OBLIQUE_DIGITS`` significant digits first,
# so the rule text shows the very weights the tree computes with.
#
# Exactness: direction ``j`` is computed in float32 as ``w_j0 * x[f_j0] + w_j1 * x[f_j1] + ...``,
# left to right, with an unused slot (weight 0) contributing exactly 0. :func:`project_states`
# (numpy) and the compiled walk (:func:`predict_one`, through ``_project_one``) do the same
# float32 operations in the same order, so the compiled tree agrees with scikit-learn's
# ``predict`` on ``project_states(x)`` exactly, as for axis-aligned trees.


class _ObliqueSplits:
    """What the two oblique estimators share: fitting on, and reading, the projected features.

    ``tree_`` is a scikit-learn tree on the projected features; ``projection_feature_`` and
    ``projection_weight_`` (``[n_directions, k]``) define the projection, and ``n_features_in_``
    is the number of raw features. ``apply`` and ``decision_path`` (and each estimator's
    ``predict``) take raw states and project them first.
    """

    _oblique_kind = "classifier"  # which directions oblique_directions computes

    def fit(self, X, y, sample_weight=None, check_input=True, projection=None):
        X = np.asarray(X, np.float32)
        if projection is None:
            projection = oblique_directions(X, y, sample_weight, kind=self._oblique_kind)
        self.projection_feature_, self.projection_weight_ = projection
        super().fit(project_states(self, X), y, sample_weight=sample_weight)
        self.n_features_in_ = X.shape[1]
        return self

    def _projected(self, X) -> np.ndarray:
        return np.ascontiguousarray(project_states(self, np.asarray(X, np.float32)))

    def apply(self, X, check_input=True):
        return self.tree_.apply(self._projected(X))

    def decision_path(self, X, check_input=True):
        return self.tree_.decision_path(self._projected(X))


class ObliqueTreeClassifier(_ObliqueSplits, DecisionTreeClassifier):
    """A ``DecisionTreeClassifier`` whose splits test weighted sums of a few features (the
    first linear discriminant of the actions on each combination of features); ``predict``
    and ``predict_proba`` take raw states and project them first."""

    def predict_proba(self, X, check_input=True):
        proba = self.tree_.predict(self._projected(X))[:, : self.n_classes_]
        total = proba.sum(axis=1, keepdims=True)
        return proba / np.where(total == 0, 1.0, total)

    def predict(self, X, check_input=True):
        return self.classes_.take(np.argmax(self.tree_.predict(self._projected(X)), axis=1))


class ObliqueTreeRegressor(_ObliqueSplits, DecisionTreeRegressor):
    """A ``DecisionTreeRegressor`` (continuous actions) whose splits test weighted sums of a few
    features: as :class:`ObliqueTreeClassifier`, with each pair's direction the least-squares
    one of the actions on those features (:func:`oblique_directions` with ``kind="regressor"``).
    """

    _oblique_kind = "regressor"

    def predict(self, X, check_input=True):
        values = self.tree_.predict(self._projected(X))  # as DecisionTreeRegressor.predict
        return values[:, 0] if self.n_outputs_ == 1 else values[:, :, 0]


OBLIQUE_TREES = (ObliqueTreeClassifier, ObliqueTreeRegressor)


def project_states(tree, states) -> np.ndarray:
    """``[N, n_features]`` raw float32 states -> ``[N, n_directions]`` projected features (the
    reference computation; the states themselves for an axis-aligned tree)."""
    x = np.asarray(states, np.float32)
    if not is_oblique(tree):
        return x
    feature, weight = projection(tree)
    with np.errstate(invalid="ignore", over="ignore"):
        terms = np.where(weight != 0, x[..., feature] * weight, np.float32(0)).astype(np.float32)
        z = terms[..., 0]
        for slot in range(1, feature.shape[1]):
            z = (z + terms[..., slot]).astype(np.float32)
    return np.ascontiguousarray(z, np.float32)


def oblique_directions(
    states,
    actions,
    sample_weight=None,
    max_features_per_split: int = MAX_FEATURES_PER_SPLIT,
    kind: str = "classifier",
):
    """The per-tree set of directions: the identity, then for each combination of
    ``max_features_per_split`` features the first linear discriminant of ``actions`` on them
    (``kind="regressor"``, continuous actions: the least-squares direction, the weighted linear
    regression of the actions on them; several action dimensions: the leading left singular
    vector of the coefficients).

    Returns ``(feature [n_directions, k] int32, weight [n_directions, k] float32)``; the number
    of directions depends only on the state width and ``k``, so refits keep their shapes.
    """
    from itertools import combinations

    k = int(max_features_per_split)
    x = np.asarray(states, np.float64)
    y = np.asarray(actions)
    n, d = x.shape
    w = np.ones(n) if sample_weight is None else np.asarray(sample_weight, np.float64)
    w = w / w.sum()
    xs, std = _standardised(x, w)
    features = [[i] + [i] * (k - 1) for i in range(d)]
    weights = [[1.0] + [0.0] * (k - 1) for _ in range(d)]
    for combo in combinations(range(d), k) if k >= 2 else ():
        sub = xs[:, combo]
        if kind == "regressor":
            direction = _least_squares_direction(sub, y, w, k)
            features.append(list(combo))
            weights.append(_rounded_direction(direction, std[list(combo)]))
            continue
        within, between = _scatter(sub, y, w)
        values, vectors = np.linalg.eig(np.linalg.solve(within, between))
        if np.max(np.abs(values)) <= 1e-12:  # one class only: no discriminant; the diagonal
            direction = np.ones(k)
        else:
            direction = np.real(vectors[:, int(np.argmax(np.real(values)))])
        features.append(list(combo))
        weights.append(_rounded_direction(direction, std[list(combo)]))
    return np.asarray(features, np.int32), np.asarray(weights, np.float32)


def _standardised(x: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(xs, std)``: the states centred and scaled by their ``w``-weighted mean and standard
    deviation (``w`` sums to 1; a constant feature keeps a scale of 1)."""
    mean = w @ x
    std = np.sqrt(w @ (x - mean) ** 2)
    std = np.where(std > 0, std, 1.0)
    return (x - mean) / std, std


def _scatter(xs: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(within, between)``: the ``w``-weighted within- and between-action scatter of ``xs``
    (``w`` sums to 1; the within scatter carries a ridge of ``1e-6``), whose generalised
    eigenvectors are the linear discriminants of the actions ``y``."""
    k = xs.shape[1]
    within = 1e-6 * np.eye(k)
    between = np.zeros((k, k))
    centre = w @ xs
    for c in np.unique(y):
        in_c = y == c
        wc = w[in_c].sum()
        if wc <= 0:
            continue
        mu = (w[in_c] @ xs[in_c]) / wc
        dev = xs[in_c] - mu
        within += (dev * w[in_c, None]).T @ dev
        between += wc * np.outer(mu - centre, mu - centre)
    return within, between


def _least_squares_direction(sub: np.ndarray, y: np.ndarray, w: np.ndarray, k: int) -> np.ndarray:
    """The (standardised) direction along which ``y`` changes most linearly on ``sub``: the
    weighted least-squares coefficients (several outputs: their leading left singular vector);
    the diagonal where ``y`` is constant."""
    y = np.asarray(y, np.float64).reshape(len(sub), -1)
    centred = y - w @ y
    gram = (sub * w[:, None]).T @ sub + 1e-6 * np.eye(k)
    coef = np.linalg.solve(gram, (sub * w[:, None]).T @ centred)  # [k, n_outputs]
    if np.max(np.abs(coef)) <= 1e-12:
        return np.ones(k)
    return np.linalg.svd(coef)[0][:, 0]


def _rounded_direction(direction: np.ndarray, std: np.ndarray) -> list[float]:
    """A standardised direction in the features' own units, unit length, its largest weight
    positive, each weight rounded to ``OBLIQUE_DIGITS`` significant digits."""
    direction = direction / std
    direction = direction / np.linalg.norm(direction)
    direction = direction * np.sign(direction[np.argmax(np.abs(direction))])
    return [round_significant(w, OBLIQUE_DIGITS) for w in direction]


def round_significant(x: float, digits: int) -> float:
    """``x`` rounded to ``digits`` significant digits (so it prints as it computes)."""
    if x == 0 or not np.isfinite(x):
        return 0.0
    return float(f"{x:.{digits}g}")


# --- per-node directions: each split's own discriminants, on every feature ----------------------
#
# ``split="oblique-node"``: the directions weigh every feature, and are computed where the splits
# are, not once on the whole data set. Block 0 holds the linear discriminants of the actions on
# all the states (the root's); then, ``NODE_PASSES`` times, the tree is fitted on the directions
# so far and each of its other splits' states (heap positions 1 .. 2**depth - 2) give their own
# discriminants, a block each, which the next fit may split on (a greedy, top-down refinement:
# a child's directions follow its parent's split). A classifier's block has ``2 n_features``
# rows: the leading ``min(n_classes - 1, n_features)`` discriminants of the node's actions (the
# generalised eigenvectors of the between- and within-action scatter, standardised on the
# node's states), then each action's against the others, then each pair of actions' on their
# own states (distinct rows, in that order, as many as fit); a regressor's block is its one
# least-squares direction. Unused rows (a leaf, one action, fewer discriminants) weigh
# nothing, a constant feature no split can use. So the number of directions depends only on
# the state width, the depth and the kind, and refits keep their shapes. The weights are
# rounded as every oblique weight is (``OBLIQUE_DIGITS``); the intermediate fits are unpruned,
# so the directions do not depend on ``ccp_alpha`` and every alpha of one pruning path prunes
# the same tree.

NODE_PASSES = 2  # refits that add the splits' own directions (2: they settle on LunarLander)
NODE_MAX_DEPTH = 5  # 2**depth - 2 splits a pass, each a block of directions


def node_directions(
    states,
    actions,
    sample_weight=None,
    *,
    max_depth: int,
    kind: str = "classifier",
    random_state: int = 0,
):
    """The directions of ``split="oblique-node"``: the identity, then blocks of
    discriminants on all features, the root's and, over ``NODE_PASSES`` refits, each other
    split's, computed on the states that reach it (see "per-node directions" above).

    Returns ``(feature [n_directions, n_features] int32, weight [n_directions, n_features]
    float32)`` with ``n_directions = n_features + block * (1 + NODE_PASSES * (2**max_depth -
    2))``, ``block`` being ``2 n_features`` (classifier) or 1 (regressor).
    """
    x32 = np.asarray(states, np.float32)
    x = x32.astype(np.float64)
    y = np.asarray(actions)
    n, d = x.shape
    w = np.ones(n) if sample_weight is None else np.asarray(sample_weight, np.float64)
    size = 2 * d if kind == "classifier" else 1
    blocks = [_node_block(x, y, w, kind, size)]
    estimator = ObliqueTreeRegressor if kind == "regressor" else ObliqueTreeClassifier
    for _ in range(NODE_PASSES):
        tree = estimator(max_depth=max_depth, random_state=random_state)
        tree.fit(x32, y, sample_weight=sample_weight, projection=_node_projection(d, blocks))
        reached, splits = _heap_membership(tree, x32, max_depth)
        for heap in range(1, 2**max_depth - 1):
            at = reached[:, heap]
            blocks.append(
                _node_block(x[at], y[at], w[at], kind, size)
                if heap in splits
                else np.zeros((size, d))
            )
    return _node_projection(d, blocks)


def _node_projection(d: int, blocks) -> tuple[np.ndarray, np.ndarray]:
    """The identity rows (as :func:`oblique_directions` lays them out, ``d`` slots wide), then
    every block's rows, each weighing all ``d`` features in order."""
    rows = np.concatenate(blocks) if blocks else np.zeros((0, d))
    feature = np.concatenate(
        [np.repeat(np.arange(d)[:, None], d, axis=1), np.tile(np.arange(d), (len(rows), 1))]
    )
    weight = np.concatenate([np.tile(np.eye(d)[0], (d, 1)), rows])  # x[i] = 1 x[i] + 0 ...
    return feature.astype(np.int32), weight.astype(np.float32)


def _heap_membership(tree, x32: np.ndarray, max_depth: int) -> tuple[np.ndarray, set]:
    """``([n, 2**(max_depth + 1) - 1] bool, splits)``: whether each state reaches each heap
    position (a node's position in the complete heap, root 0, children ``2h+1`` and ``2h+2``;
    none below a leaf), and the positions that split."""
    t = tree.tree_
    heap_of = np.full(t.node_count, -1)
    stack = [(0, 0)]
    while stack:
        node, heap = stack.pop()
        heap_of[node] = heap
        if t.children_left[node] != -1:
            stack.append((t.children_left[node], 2 * heap + 1))
            stack.append((t.children_right[node], 2 * heap + 2))
    path = tree.decision_path(x32).tocoo()
    reached = np.zeros((x32.shape[0], 2 ** (max_depth + 1) - 1), bool)
    reached[path.row, heap_of[path.col]] = True
    return reached, {int(heap_of[i]) for i in np.flatnonzero(t.children_left != -1)}


def _node_block(x: np.ndarray, y: np.ndarray, w: np.ndarray, kind: str, size: int) -> np.ndarray:
    """``[size, d]`` rounded directions of one node's states (zero rows where there is
    nothing to discriminate): see "per-node directions" above."""
    from itertools import combinations

    n, d = x.shape
    block = np.zeros((size, d))
    if n == 0 or w.sum() <= 0:
        return block
    w = w / w.sum()
    xs, std = _standardised(x, w)
    if kind == "regressor":
        if np.ptp(np.asarray(y, np.float64).reshape(n, -1), axis=0).max() > 0:
            block[0] = _rounded_direction(_least_squares_direction(xs, y, w, d), std)
        return block
    classes = np.unique(y)
    rows = list(_discriminants(xs, y, w, min(len(classes) - 1, d)))
    for c in classes:  # each action against the others
        rows += _discriminants(xs, y == c, w, 1)
    for a, b in combinations(classes, 2):  # each pair of actions, on their states
        pair = (y == a) | (y == b)
        rows += _discriminants(xs[pair], y[pair], w[pair], 1)
    kept: list = []
    for row in (_rounded_direction(_without_noise(v), std) for v in rows):
        if row not in kept and len(kept) < size:
            kept.append(row)
    if kept:
        block[: len(kept)] = kept
    return block


def _without_noise(v: np.ndarray) -> np.ndarray:
    """A standardised direction with the weights below ``1e-4`` of its largest set to 0: a
    feature constant on the states it was computed on gets round-off (``8.7e-12 left leg
    contact``) or the ridge's trace, not a weight that could move a split."""
    return np.where(np.abs(v) < 1e-4 * np.abs(v).max(), 0.0, v)


def _discriminants(xs: np.ndarray, y: np.ndarray, w: np.ndarray, n: int) -> list[np.ndarray]:
    """The ``n`` leading linear discriminants of ``y`` on the standardised states ``xs``
    (generalised eigenvectors of the between- and within-action scatter, ridge ``1e-6``), those
    with a positive eigenvalue."""
    from scipy.linalg import eigh

    if n <= 0 or w.sum() <= 0:
        return []
    within, between = _scatter(xs, y, w / w.sum())
    values, vectors = eigh(between, within)  # ascending
    order = np.argsort(-values, kind="stable")[:n]
    return [vectors[:, j] for j in order if values[j] > 1e-12]
