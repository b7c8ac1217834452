"""Decision trees: fit with scikit-learn, compile to fixed-shape JAX arrays, predict, read.

The compiled :class:`TreeArrays` is padded to the node capacity of its *configured* maximum
depth (``2**(depth+1) - 1`` nodes), so every refit of a depth-``d`` tree has the same shapes and
reuses every compiled rollout and fidelity function.

Exactness: scikit-learn casts inputs to float32 and sends a sample left iff
``x[feature] <= threshold`` with a float64 threshold. We store, for each split, the largest
float32 not above that threshold; for every float32 ``x`` (including +-inf) the comparison in
float32 is then exactly scikit-learn's. A classifier's leaves hold ``classes_[argmax(value)]``,
as ``DecisionTreeClassifier.predict`` does; a regressor's (continuous actions) hold its leaf
values, one per output (action dimension), as float32: the prediction is
``DecisionTreeRegressor.predict`` cast to float32. Both kinds go through the one compiler, the
one heap walk (:func:`leaf_index`) and the one reading (:func:`walk`). This module tells the two
scikit-learn estimators apart where their arrays differ (a class per leaf, or values); which
kind acts in an environment is its action space's to say (:mod:`gailjax.spaces`).

The tree is stored as a complete binary heap (a leaf above full depth is padded with filler splits),
so prediction is ``depth`` steps of index arithmetic, ``node = 2 node + 1 + (x[f] > t)``, with no
branches and no child pointers.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor

from gailjax import spaces
from gailjax.checks import MAX_DEPTH, check_depth, check_states
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.files import json_array, json_int
from gailjax.policies import Policy
from gailjax.settings import PAPER_CCP_ALPHA as PAPER_CCP_ALPHA
from gailjax.settings import SPLITS

MAX_FEATURES_PER_SPLIT = 2
OBLIQUE_DIGITS = 2  # significant digits of an oblique split's weights
KINDS = ("classifier", "regressor")
SKLEARN_TREES = (DecisionTreeClassifier, DecisionTreeRegressor)


@struct.dataclass
class TreeArrays:
    """A decision tree of depth <= ``max_depth`` laid out as a complete binary heap.

    Split ``i`` (``0 <= i < 2**d - 1``) has children ``2i+1`` (taken iff ``x[feature[i]] <=
    threshold[i]``) and ``2i+2``; after exactly ``d`` steps a sample reaches heap node ``h`` and is
    given ``leaf_action[h - (2**d - 1)]``: an int32 action index (a classifier) or a float32 row of
    action values ``[action_dim]`` (a regressor). A scikit-learn leaf above depth ``d`` is padded
    with filler splits (``is_split`` False) whose descendants all carry its action, so the walk
    needs no branches and every tree of one depth has the same shapes. A filler split's threshold is
    ``+inf``: every state goes left there, so each scikit-learn leaf is reached at exactly one heap
    leaf (its leftmost), which numbers the leaves.
    """

    feature: jax.Array  # [2**d - 1] int32
    threshold: jax.Array  # [2**d - 1] float32
    is_split: jax.Array  # [2**d - 1] bool: a real scikit-learn split (not filler)
    leaf_action: jax.Array  # [2**d] int32 (classifier) or [2**d, action_dim] float32 (regressor)
    n_features: int = struct.field(pytree_node=False)
    # oblique trees only (see "oblique splits" below): `feature` indexes the projected features
    proj_feature: jax.Array | None = None  # [n_directions, k] int32
    proj_weight: jax.Array | None = None  # [n_directions, k] float32

    @property
    def max_depth(self) -> int:
        """The depth this tree was compiled for (static: from the array shape)."""
        return int(self.feature.shape[-1] + 1).bit_length() - 1

    @property
    def is_regressor(self) -> bool:
        """True where leaves hold continuous action values (static: from the dtype)."""
        return bool(jnp.issubdtype(self.leaf_action.dtype, jnp.floating))

    @property
    def n_leaves(self) -> int:
        """Number of leaves of the scikit-learn tree."""
        return int(np.asarray(self.is_split).sum()) + 1


def capacity(max_depth: int) -> int:
    """Node capacity of a binary tree of depth ``max_depth``: ``2**(max_depth+1) - 1``."""
    return 2 ** (max_depth + 1) - 1


# --- fitting --------------------------------------------------------------------------------------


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
    if split == "oblique":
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
    from gailjax.pruning import merge_same_leaves  # (it reads this module)

    return merge_same_leaves(tree)  # no split that changes nothing: see gailjax.pruning


def check_split(split) -> str:
    if split not in SPLITS:
        raise GailjaxError(f"split: expected 'axis' or 'oblique', got {split!r}")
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


# --- compiling ------------------------------------------------------------------------------------


def compile_tree(
    tree: DecisionTreeClassifier | DecisionTreeRegressor, max_depth: int | None = None
) -> TreeArrays:
    """Compile a fitted tree into :class:`TreeArrays` padded for ``max_depth``.

    ``max_depth`` defaults to the estimator's ``max_depth`` parameter (not the depth it happened
    to reach), so all refits of one configuration share shapes. A classifier's leaves get its
    classes (int32), a regressor's its values ``[n_outputs]`` (float32).
    """
    if not isinstance(tree, SKLEARN_TREES) or not hasattr(tree, "tree_"):
        raise GailjaxError(
            "tree: expected a fitted sklearn DecisionTreeClassifier or DecisionTreeRegressor"
        )
    if max_depth is None:
        max_depth = tree.max_depth if tree.max_depth is not None else max(tree.get_depth(), 1)
    max_depth = check_depth(max_depth)
    t = tree.tree_
    regressor = isinstance(tree, DecisionTreeRegressor)
    if t.n_outputs != 1 and not regressor:
        raise GailjaxError("tree: multi-output classifiers are not supported")
    if t.max_depth > max_depth:
        raise GailjaxError(f"max_depth: the tree has depth {t.max_depth} > {max_depth}")
    n_splits, n_leaves = 2**max_depth - 1, 2**max_depth
    feature = np.zeros(n_splits, np.int32)
    threshold = np.full(n_splits, np.inf, np.float32)  # filler: every state goes left
    is_split = np.zeros(n_splits, bool)
    if regressor:  # one value per output: what DecisionTreeRegressor.predict returns
        node_action = t.value[:, :, 0].astype(np.float32)
        leaf_action = np.zeros((n_leaves, t.n_outputs), np.float32)
    else:
        node_action = np.asarray(tree.classes_)[np.argmax(t.value[:, 0, :], axis=1)]
        leaf_action = np.zeros(n_leaves, np.int32)
    node_threshold = float32_floor(t.threshold)

    stack = [(0, 0, 0)]  # (sklearn node, heap index, level)
    while stack:
        node, heap, level = stack.pop()
        if t.children_left[node] != -1:
            feature[heap] = t.feature[node]
            threshold[heap] = node_threshold[node]
            is_split[heap] = True
            stack.append((t.children_left[node], 2 * heap + 1, level + 1))
            stack.append((t.children_right[node], 2 * heap + 2, level + 1))
        else:
            # Every heap leaf below this node carries its action: leaves at depth `max_depth`
            # under heap node h are the contiguous range [h * 2**k + 2**k - 1, ...) (k levels down).
            k = max_depth - level
            first = heap * 2**k + 2**k - 1 - n_splits
            leaf_action[first : first + 2**k] = node_action[node]
    # device_put, not jnp.asarray: the arrays are fresh and typed, and jnp.asarray of a numpy
    # array compiles a small copy program per shape (~10 ms each, in every process)
    return TreeArrays(
        feature=jax.device_put(feature),
        threshold=jax.device_put(threshold),
        is_split=jax.device_put(is_split),
        leaf_action=jax.device_put(leaf_action),
        n_features=int(tree.n_features_in_),
        **_projection_fields(tree),
    )


def float32_floor(threshold) -> np.ndarray:
    """The largest float32 not above each float64 threshold.

    For float32 ``x``: ``x <= t64`` iff ``x <= float32_floor(t64)``.
    """
    t64 = np.asarray(threshold, dtype=np.float64)
    t32 = t64.astype(np.float32)
    too_big = t32.astype(np.float64) > t64
    return np.where(too_big, np.nextafter(t32, np.float32(-np.inf)), t32).astype(np.float32)


# --- predicting -----------------------------------------------------------------------------------


# Trees with at most this many (split, feature) pairs walk by selection, the others by gathers:
# the select walk's compile time grows with the pairs. Which walk runs faster depends on the
# CPU (`python benchmarks/tree_predict.py` times both, side by side).
SELECT_WALK_LIMIT = 192


def leaf_index(tree: TreeArrays, obs: jax.Array) -> jax.Array:
    """THE walk: the heap leaf (``0 .. 2**d - 1``) ONE observation ``[n_features]`` reaches,
    ``node = 2 node + 1 + (x[f] > t)`` for ``d`` steps; jittable, vmap it for batches.

    Small trees (``(2**d - 1) x n_features <= SELECT_WALK_LIMIT``: depth <= 5 on up to 6
    features) take each step without a gather: the feature a split reads is chosen from the
    state's features by ``where`` on its index, and the step by ``where`` on the node, so under
    ``vmap`` the whole walk is element-wise over columns and XLA fuses it into one loop over
    the states instead of a gather per step (which is faster depends on the CPU:
    ``benchmarks/tree_predict.py``). The comparisons are the
    same float32 ``x > t``, so both forms reach the same leaf for every state, NaN and +-inf
    included."""
    chex.assert_shape(obs, (tree.n_features,))  # one state (trace time); vmap for batches
    obs = _project_one(tree, obs)  # oblique trees: the projection in front of the walk
    n_splits, n_columns = tree.feature.shape[-1], obs.shape[-1]
    node = jnp.int32(0)
    if n_splits * n_columns > SELECT_WALK_LIMIT:
        for _ in range(tree.max_depth):
            go_right = obs[tree.feature[node]] > tree.threshold[node]
            node = 2 * node + 1 + go_right.astype(jnp.int32)
        return node - n_splits
    columns = [obs[j] for j in range(n_columns)]
    for level in range(tree.max_depth):
        go_right = jnp.bool_(False)
        for k in range(2**level - 1, 2 ** (level + 1) - 1):  # the splits of this level
            x = columns[0]
            for j in range(1, n_columns):
                x = jnp.where(tree.feature[k] == j, columns[j], x)
            go_right = go_right | ((node == k) & (x > tree.threshold[k]))
        node = 2 * node + 1 + go_right.astype(jnp.int32)
    return node - n_splits


def predict_one(tree: TreeArrays, obs: jax.Array) -> jax.Array:
    """The tree's action for ONE observation ``[n_features]``: an int32 index (classifier) or
    float32 values ``[action_dim]`` (regressor); jittable, vmap it for batches."""
    return tree.leaf_action[leaf_index(tree, obs)]


predict_batch = jax.vmap(predict_one, in_axes=(None, 0))
"""The tree's actions for ``[N, n_features]`` observations; jittable."""

_predict_batch_jit = jax.jit(predict_batch)
_leaf_index_batch_jit = jax.jit(jax.vmap(leaf_index, in_axes=(None, 0)))


def _checked(tree, states) -> tuple[TreeArrays, np.ndarray, bool]:
    if isinstance(tree, SKLEARN_TREES):
        tree = compile_tree(tree)
    if not isinstance(tree, TreeArrays):
        raise GailjaxTypeError(
            f"tree: expected TreeArrays or a fitted DecisionTreeClassifier or "
            f"DecisionTreeRegressor, got {type(tree).__name__}"
        )
    states = check_states(states, name="states", allow_inf=True, n_features=tree.n_features)
    single = states.ndim == 1
    return tree, states[None] if single else states, single


ALIGN = 64  # bytes: the CPU backend uses a host array's memory as is from this alignment
PIECE_ROWS = 1 << 16  # the smallest piece of a large batch used in place


def _on_device(batch: np.ndarray) -> jax.Array:
    """Checked numpy states as a device array. On the CPU backend ``jax.device_put`` of a
    C-contiguous float32 array aligned to 64 bytes uses its memory without a copy of the bulk;
    others are copied once, as passing numpy to a jitted
    function would. The caller reads the result before returning, so the alias ends there."""
    return jax.device_put(np.ascontiguousarray(batch))


def _batch_on_device(jitted, tree: TreeArrays, batch: np.ndarray) -> np.ndarray:
    """``jitted(tree, batch)`` as numpy, from numpy states, without a host->device copy of
    the bulk and with few compiled shapes.

    The body of a large batch, from its first row on a 64-byte boundary (numpy's large arrays
    usually start 16 bytes past a page), is used in place: a multiple of :data:`PIECE_ROWS`
    rows, a row count XLA vectorises well (an odd count vectorises poorly:
    ``benchmarks/tree_predict.py`` shows both), and few compiled shapes. The rows before and
    after it are copied into one zero-padded array of a power-of-two size (at least 64 rows),
    so any N runs at most two programs. An array that cannot be aligned (a row stride that is
    no multiple of 4 bytes) is copied first. The result is a new, writable array, as
    scikit-learn's is.
    """
    batch = np.ascontiguousarray(batch)
    n = batch.shape[0]
    skip = _rows_to_alignment(batch) if n >= PIECE_ROWS else 0  # small: copied whole anyway
    if n >= PIECE_ROWS and (batch.ctypes.data + skip * batch.strides[0]) % ALIGN:
        batch, skip = _aligned_copy(batch), 0
    body = (n - skip) // PIECE_ROWS * PIECE_ROWS if n - skip >= PIECE_ROWS else 0
    skip = skip if body else 0  # a small batch is copied whole into the padded array
    end = skip + body
    body_out = jitted(tree, _on_device(batch[skip:end])) if body else None
    rest_rows = n - body
    if body and not rest_rows:
        return np.array(body_out)
    padded = np.zeros((max(64, 1 << (rest_rows - 1).bit_length()),) + batch.shape[1:], batch.dtype)
    padded[:skip], padded[skip:rest_rows] = batch[:skip], batch[end:]
    rest = np.asarray(jitted(tree, jax.device_put(padded)))
    if not body:
        return rest[:n].copy()
    return np.concatenate([rest[:skip], np.asarray(body_out), rest[skip:rest_rows]])


def _aligned_copy(batch: np.ndarray) -> np.ndarray:
    """A C-contiguous copy of ``batch`` whose data starts on an :data:`ALIGN` boundary."""
    raw = np.empty(batch.nbytes + ALIGN, np.uint8)
    start = (-raw.ctypes.data) % ALIGN
    out = raw[start : start + batch.nbytes].view(batch.dtype).reshape(batch.shape)
    out[...] = batch
    return out


def _rows_to_alignment(batch: np.ndarray) -> int:
    """Rows before the first that starts on an :data:`ALIGN` boundary (0: the first does, or
    none can)."""
    row, data = batch.strides[0], batch.ctypes.data
    for k in range(ALIGN):
        if (data + k * row) % ALIGN == 0:
            return k
    return 0


def predict(tree: TreeArrays | DecisionTreeClassifier | DecisionTreeRegressor, states):
    """Checked batch prediction: exactly ``sklearn``'s ``predict`` on the same states (a
    regressor's as float32, in scikit-learn's shape: ``[N]`` for one output).

    ``states`` is one state ``[n_features]`` or a batch ``[N, n_features]``; +-inf is allowed
    (it goes past every threshold), NaN is an error.
    """
    tree, batch, single = _checked(tree, states)
    out = _batch_on_device(_predict_batch_jit, tree, batch)
    if tree.is_regressor and out.shape[-1] == 1:
        out = out[:, 0]
    return out[0] if single else out


def leaf_indices(tree: TreeArrays | DecisionTreeClassifier | DecisionTreeRegressor, states):
    """The heap leaf each state reaches, checked like :func:`predict`:
    ``tree.leaf_action[leaf_indices(tree, s)] == predict(tree, s)``, and each index is the
    ``heap_leaf`` of one of :func:`leaves`' entries."""
    tree, batch, single = _checked(tree, states)
    out = _batch_on_device(_leaf_index_batch_jit, tree, batch)
    return out[0] if single else out


def _tree_act(tree: TreeArrays, obs: jax.Array, key: jax.Array) -> jax.Array:
    del key
    return predict_one(tree, obs)


class _SpaceTreeAct(NamedTuple):
    """``act_fn`` of a tree acting in an action space: its leaf's action as the space takes it
    (a box clips a regression tree's leaf values to its bounds)."""

    space: Any

    def __call__(self, tree: TreeArrays, obs: jax.Array, key: jax.Array) -> jax.Array:
        del key
        return self.space.clip(predict_one(tree, obs))


def as_policy(
    tree: TreeArrays | DecisionTreeClassifier | DecisionTreeRegressor,
    name: str = "tree",
    *,
    space=None,
    action_low: Sequence[float] | None = None,
    action_high: Sequence[float] | None = None,
) -> Policy:
    """A compiled tree as a :class:`~gailjax.policies.Policy` (deterministic), acting in
    ``space`` (an :class:`~gailjax.envs.EnvSpec`'s ``action_space``: a box clips a regression
    tree's actions to its bounds). ``action_low`` and ``action_high`` stand for a box."""
    if isinstance(tree, SKLEARN_TREES):
        tree = compile_tree(tree)
    if (action_low is None) != (action_high is None):
        raise GailjaxError("action_low, action_high: give both or neither")
    if action_low is not None:
        if not tree.is_regressor:
            raise GailjaxError("action_low, action_high: only a regression tree is clipped")
        bounds = (tuple(map(float, action_low)), tuple(map(float, action_high)))
        if len(bounds[0]) != tree.leaf_action.shape[-1] or len(bounds[1]) != len(bounds[0]):
            raise GailjaxError(
                f"action_low, action_high: expected {tree.leaf_action.shape[-1]} bounds each "
                f"(the tree's outputs), got {len(bounds[0])} and {len(bounds[1])}"
            )
        space = spaces.Box(*bounds)
    if space is None:
        return Policy(params=tree, act_fn=_tree_act, name=name)
    return Policy(params=tree, act_fn=_SpaceTreeAct(space), name=name)


# --- reading --------------------------------------------------------------------------------------


class Step(NamedTuple):
    """One step of :func:`walk`, the tree read depth-first, left before right."""

    kind: str  # "if" (a split, before its left subtree), "else" (before its right), "leaf"
    depth: int  # 0 at the root
    feature: int = -1  # "if" / "else": the split's feature
    threshold: float = 0.0  # "if" / "else": x[feature] <= threshold goes left
    heap_leaf: int = -1  # "leaf": its index into leaf_action
    action: int | tuple[float, ...] = -1  # "leaf": its action (a regressor's: its values)
    number: int = 0  # "leaf": 1, 2, ... left to right


def walk(tree: TreeArrays | DecisionTreeClassifier | DecisionTreeRegressor) -> list[Step]:
    """The tree's real splits and leaves in reading order (filler splits skipped): the one
    reading of the heap that :func:`rules`, :func:`leaves` and the report use."""
    if isinstance(tree, SKLEARN_TREES):
        tree = compile_tree(tree)
    feature = np.asarray(tree.feature)
    threshold = np.asarray(tree.threshold)
    is_split = np.asarray(tree.is_split)
    leaf_action = np.asarray(tree.leaf_action)
    n_splits = len(feature)
    steps: list[Step] = []
    n_leaves = 0

    def visit(heap: int, depth: int):
        nonlocal n_leaves
        if heap >= n_splits or not is_split[heap]:
            while heap < n_splits:  # filler: its leftmost heap leaf stands for the leaf
                heap = 2 * heap + 1
            leaf, n_leaves = heap - n_splits, n_leaves + 1
            row = leaf_action[leaf]
            action = tuple(map(float, row)) if row.ndim else int(row)
            steps.append(Step("leaf", depth, heap_leaf=leaf, action=action, number=n_leaves))
            return
        split = dict(depth=depth, feature=int(feature[heap]), threshold=float(threshold[heap]))
        steps.append(Step("if", **split))
        visit(2 * heap + 1, depth + 1)
        steps.append(Step("else", **split))
        visit(2 * heap + 2, depth + 1)

    visit(0, 0)
    return steps


class Leaf(NamedTuple):
    """One leaf of the tree: its number, where it sits on the heap, its action and the path."""

    number: int  # 1, 2, ... left to right, as rules(numbered=True) prints them
    heap_leaf: int  # index into TreeArrays.leaf_action (what leaf_indices returns)
    action: int | tuple[float, ...]  # a regressor's: its action values
    conditions: tuple[str, ...]  # e.g. ("pole angle <= 0.01", "cart velocity > -0.3")


def _namer(tree: TreeArrays, feature_names, action_names, precision: int):
    fnames = list(feature_names) if feature_names is not None else None
    if fnames is not None and len(fnames) != tree.n_features:
        raise GailjaxError(
            f"feature_names: {len(fnames)} names for a tree on {tree.n_features} features"
        )

    split_names = split_feature_names(tree, fnames)  # weighted sums if oblique

    def condition(step: Step, side: str) -> str:
        return f"{split_names[step.feature]} {side} {step.threshold:.{precision}g}"

    def action(a) -> str:
        if isinstance(a, tuple):  # continuous: "torque = -1.73"
            names = list(action_names) if action_names is not None else []
            if len(names) != len(a):
                names = [f"a[{i}]" for i in range(len(a))]
            return ", ".join(f"{n} = {v:.{precision}g}" for n, v in zip(names, a, strict=True))
        if action_names is not None and 0 <= a < len(action_names):
            return f"{action_names[a]} (action {a})"
        return f"action {a}"

    return condition, action


def leaves(
    tree: TreeArrays | DecisionTreeClassifier | DecisionTreeRegressor,
    feature_names: Sequence[str] | None = None,
    *,
    precision: int = 4,
) -> list[Leaf]:
    """The tree's leaves, left to right, with the conditions on the way to each."""
    if isinstance(tree, SKLEARN_TREES):
        tree = compile_tree(tree)
    condition, _ = _namer(tree, feature_names, None, precision)
    path: list[str] = []
    found = []
    for step in walk(tree):
        del path[step.depth :]
        if step.kind == "leaf":
            found.append(Leaf(step.number, step.heap_leaf, step.action, tuple(path)))
        else:
            path.append(condition(step, "<=" if step.kind == "if" else ">"))
    return found


def rules(
    tree: TreeArrays | DecisionTreeClassifier | DecisionTreeRegressor,
    feature_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    *,
    precision: int = 4,
    numbered: bool = False,
) -> str:
    """The tree as nested ``if``/``else`` text with feature and action names; with
    ``numbered``, each leaf's line ends in ``# leaf k`` (the numbers of :func:`leaves`)."""
    if isinstance(tree, SKLEARN_TREES):
        tree = compile_tree(tree)
    condition, action = _namer(tree, feature_names, action_names, precision)
    lines = []
    for step in walk(tree):
        pad = "    " * step.depth
        if step.kind == "if":
            lines.append(f"{pad}if {condition(step, '<=')}:")
        elif step.kind == "else":
            lines.append(f"{pad}else:  # {condition(step, '>')}")
        else:
            number = f"  # leaf {step.number}" if numbered else ""
            lines.append(f"{pad}{action(step.action)}{number}")
    return "\n".join(lines)


# --- the tree as data (JSON): written beside tree.pkl, read back without running any code ---------

TREE_FORMAT = "gailjax.tree/1"


def tree_to_json(tree: DecisionTreeClassifier | DecisionTreeRegressor) -> dict:
    """A fitted tree as plain JSON data: its kind, parameters, classes (a classifier's) and
    every node (with its class weights, or a regressor's values per output).

    :func:`tree_from_json` rebuilds an estimator that predicts, prints and plots exactly as the
    original; reading it runs no code (unlike a pickle), so a shared results folder is safe.
    """
    if not isinstance(tree, SKLEARN_TREES) or not hasattr(tree, "tree_"):
        raise GailjaxTypeError(
            f"tree: expected a fitted DecisionTreeClassifier or DecisionTreeRegressor, got "
            f"{type(tree)}"
        )
    state = tree.tree_.__getstate__()
    nodes = state["nodes"]
    params = {
        k: v
        for k, v in tree.get_params().items()
        if v is None or isinstance(v, (bool, int, float, str))
    }
    if isinstance(tree, DecisionTreeRegressor):
        return {
            "format": TREE_FORMAT,
            "kind": "regressor",
            "params": params,
            "n_features": int(tree.tree_.n_features),  # of the split features (as a classifier's)
            "n_outputs": int(tree.n_outputs_),
            "max_depth": int(state["max_depth"]),
            "nodes": {name: nodes[name].tolist() for name in nodes.dtype.names},
            "values": np.asarray(state["values"])[:, :, 0].tolist(),
            **_projection_to_json(tree),
        }
    return {
        "format": TREE_FORMAT,
        "kind": "classifier",
        "params": params,
        "n_features": int(tree.tree_.n_features),  # of the split features (projected if oblique)
        "classes": [int(c) for c in tree.classes_],
        "max_depth": int(state["max_depth"]),
        "nodes": {name: nodes[name].tolist() for name in nodes.dtype.names},
        "values": np.asarray(state["values"])[:, 0, :].tolist(),
        **_projection_to_json(tree),
    }


def tree_from_json(data, source: str = "tree") -> DecisionTreeClassifier | DecisionTreeRegressor:
    """The estimator :func:`tree_to_json` wrote, checked field by field (a damaged or crafted
    file gets a clear error naming ``source``, never a half-built tree)."""
    from sklearn.tree._tree import NODE_DTYPE, Tree

    def bad(why):
        return GailjaxError(f"{source}: not a gailjax tree file ({why})")

    if not isinstance(data, dict) or data.get("format") != TREE_FORMAT:
        raise bad(f"expected format {TREE_FORMAT!r}")
    regressor = data.get("kind", "classifier") == "regressor"
    if data.get("kind", "classifier") not in KINDS:
        raise bad(f"kind: expected one of {KINDS}")
    missing = [k for k in ("n_features", "nodes", "values", "params", "max_depth") if k not in data]
    missing += [k for k in (["n_outputs"] if regressor else ["classes"]) if k not in data]
    if missing:
        raise bad(f"missing or malformed field: {missing} missing")
    n_features = json_int(data["n_features"], "n_features", bad)
    max_depth = json_int(data["max_depth"], "max_depth", bad)
    values = json_array(data["values"], 2, "iuf", "values", bad).astype(np.float64)
    if regressor:  # one "class" per output: the shape of a regressor's values
        n_outputs = json_int(data["n_outputs"], "n_outputs", bad)
        if values.shape[1:] != (n_outputs,):
            raise bad(f"values: expected {n_outputs} values (n_outputs) a node")
        classes = np.arange(n_outputs, dtype=np.int64)
    else:
        classes = json_array(data["classes"], 1, "iu", "classes", bad).astype(np.int64)
        if np.any(np.diff(classes) <= 0):
            raise bad("classes: expected increasing integers (each class once)")
    node_lists, params = data["nodes"], data["params"]
    if not isinstance(node_lists, dict):
        raise bad(f"nodes: expected a table of node fields, got {type(node_lists).__name__}")
    if not isinstance(params, dict):
        raise bad(f"params: expected a table of parameters, got {type(params).__name__}")
    n_nodes = len(json_array(node_lists.get("left_child"), 1, "iu", "nodes.left_child", bad))
    if n_features < 1 or classes.ndim != 1 or classes.size < 1 or n_nodes < 1:
        raise bad("needs >= 1 feature, >= 1 class and >= 1 node")
    if values.shape != (n_nodes, classes.size) or not np.all(np.isfinite(values)):
        raise bad(f"values: expected {n_nodes} x {classes.size} finite numbers")
    nodes = np.zeros(n_nodes, dtype=NODE_DTYPE)
    for name in NODE_DTYPE.names:
        if name not in node_lists:
            raise bad(f"nodes.{name}: expected {n_nodes} entries")
        kinds = "iu" if NODE_DTYPE[name].kind in "iu" else "iuf"
        column = json_array(node_lists[name], 1, kinds, f"nodes.{name}", bad)
        if column.shape != (n_nodes,):
            raise bad(f"nodes.{name}: expected {n_nodes} entries")
        with np.errstate(over="ignore", invalid="ignore"):
            if not np.array_equal(column.astype(NODE_DTYPE[name]), column):  # fits its field
                raise bad(f"nodes.{name}: a value out of range")
        nodes[name] = column
    left, right, feature = nodes["left_child"], nodes["right_child"], nodes["feature"]
    leaf = left == -1
    index = np.arange(n_nodes)
    if not (
        np.array_equal(leaf, right == -1)
        and np.all((left[~leaf] > index[~leaf]) & (left[~leaf] < n_nodes))
        and np.all((right[~leaf] > index[~leaf]) & (right[~leaf] < n_nodes))
        and np.all((feature[~leaf] >= 0) & (feature[~leaf] < n_features))
        and np.all(np.isfinite(nodes["threshold"][~leaf]))
    ):
        raise bad("nodes: children, features or thresholds out of range")
    # a tree: every node but the root is the child of exactly one split
    parents = np.bincount(np.concatenate([left[~leaf], right[~leaf]]), minlength=n_nodes)
    if parents[0] != 0 or np.any(parents[1:] != 1):
        raise bad("nodes: not a tree (a node with no parent or with two)")
    depth = _node_depth(left, right, leaf)
    if max_depth != depth:
        raise bad(f"max_depth: {max_depth}, but its nodes make a tree of depth {depth}")
    if depth > MAX_DEPTH:
        raise bad(f"the tree is {depth} deep; gailjax reads trees of depth <= {MAX_DEPTH}")
    wanted = params.get("max_depth")
    if wanted is not None and (
        isinstance(wanted, bool) or not isinstance(wanted, int) or wanted < max(depth, 1)
    ):
        raise bad(f"params.max_depth: {wanted!r}, but the tree is {depth} deep")
    estimator = DecisionTreeRegressor() if regressor else DecisionTreeClassifier()
    try:
        estimator.set_params(**params)
    except ValueError as err:
        raise bad(f"params: {err}") from err
    if regressor:
        n_outputs = classes.size
        tree = Tree(n_features, np.ones(n_outputs, dtype=np.intp), n_outputs)
        tree.__setstate__(
            {
                "max_depth": max_depth,
                "node_count": n_nodes,
                "nodes": nodes,
                "values": values[:, :, None],
            }
        )
        estimator.tree_ = tree
        estimator.n_features_in_ = n_features
        estimator.n_outputs_ = n_outputs
        estimator.max_features_ = n_features
        return _oblique_from_json(estimator, data, bad)
    tree = Tree(n_features, np.array([classes.size], dtype=np.intp), 1)
    tree.__setstate__(
        {
            "max_depth": max_depth,
            "node_count": n_nodes,
            "nodes": nodes,
            "values": values[:, None, :],
        }
    )
    estimator.tree_ = tree
    estimator.n_features_in_ = n_features
    estimator.n_outputs_ = 1
    estimator.classes_ = classes
    estimator.n_classes_ = int(classes.size)
    estimator.max_features_ = n_features
    return _oblique_from_json(estimator, data, bad)


def _node_depth(left: np.ndarray, right: np.ndarray, leaf: np.ndarray) -> int:
    """The depth of the tree the (checked) child arrays make: its deepest leaf's level."""
    level, depth = np.array([0]), 0
    while True:
        splits = level[~leaf[level]]
        if splits.size == 0:
            return depth
        level = np.concatenate([left[splits], right[splits]])
        depth += 1


# --- a tree's parameters: where each scikit-learn node sits in the heap, and writing back ---------
#
# Refinement (gailjax.refine) keeps a tree's structure and changes only its thresholds and leaf
# actions in the compiled heap. These two functions map the heap back onto the scikit-learn
# nodes, so the refined tree is again a plain estimator that predicts exactly as its arrays.


class HeapLayout(NamedTuple):
    """Where the nodes of a fitted scikit-learn tree sit in its compiled heap."""

    split_node: np.ndarray  # [S] scikit-learn node id of each real split
    split_heap: np.ndarray  # [S] its heap index (``is_split`` is True there)
    leaf_node: np.ndarray  # [L] scikit-learn node id of each leaf
    leaf_owner: np.ndarray  # [2**d] for each heap leaf, the index into leaf_node above it


def heap_layout(tree: DecisionTreeClassifier, max_depth: int | None = None) -> HeapLayout:
    """The heap position of every split and leaf of ``tree`` compiled for ``max_depth`` (the
    same walk as :func:`compile_tree`)."""
    arrays = compile_tree(tree, max_depth)
    depth = arrays.max_depth
    t = tree.tree_
    n_splits = 2**depth - 1
    split_node, split_heap, leaf_node = [], [], []
    leaf_owner = np.full(2**depth, -1, np.int32)
    stack = [(0, 0, 0)]
    while stack:
        node, heap, level = stack.pop()
        if t.children_left[node] != -1:
            split_node.append(node)
            split_heap.append(heap)
            stack.append((t.children_left[node], 2 * heap + 1, level + 1))
            stack.append((t.children_right[node], 2 * heap + 2, level + 1))
        else:
            k = depth - level
            first = heap * 2**k + 2**k - 1 - n_splits
            leaf_owner[first : first + 2**k] = len(leaf_node)
            leaf_node.append(node)
    order = np.argsort(split_heap, kind="stable")
    return HeapLayout(
        split_node=np.asarray(split_node, np.int64)[order],
        split_heap=np.asarray(split_heap, np.int64)[order],
        leaf_node=np.asarray(leaf_node, np.int64),
        leaf_owner=leaf_owner,
    )


def with_parameters(tree: DecisionTreeClassifier, arrays: TreeArrays) -> DecisionTreeClassifier:
    """A copy of ``tree`` with the thresholds and leaf actions of ``arrays`` (a regressor's
    leaf values too: each leaf's value becomes its float32 action values, exactly).

    ``arrays`` must have ``tree``'s structure (the same ``feature`` and ``is_split`` once
    compiled at ``arrays.max_depth``, and one action across the heap leaves of each
    scikit-learn leaf): it is ``tree``'s compiled form with only thresholds or leaf actions
    changed. Each float32 threshold is stored exactly as a float64, so the copy predicts exactly
    as ``arrays`` (and compiles back to them). A leaf's class distribution becomes one-hot on its
    action; the node sample counts and impurities are the original fit's.
    """
    if not isinstance(arrays, TreeArrays):
        raise GailjaxTypeError(f"arrays: expected TreeArrays, got {type(arrays).__name__}")
    original = compile_tree(tree, arrays.max_depth)
    if not (
        np.array_equal(np.asarray(original.feature), np.asarray(arrays.feature))
        and np.array_equal(np.asarray(original.is_split), np.asarray(arrays.is_split))
        and original.n_features == arrays.n_features
    ):
        raise GailjaxError(
            "arrays: not the structure of tree (its features or splits differ); only "
            "thresholds and leaf actions may change"
        )
    layout = heap_layout(tree, arrays.max_depth)
    leaf_action = np.asarray(arrays.leaf_action)
    threshold = np.asarray(arrays.threshold, np.float32)
    if not np.all(np.isfinite(threshold[layout.split_heap])):
        raise GailjaxError("arrays: thresholds must be finite")
    actions_of_leaf = [leaf_action[layout.leaf_owner == i] for i in range(len(layout.leaf_node))]
    if any(np.any(a != a[0]) for a in actions_of_leaf):
        raise GailjaxError(
            "arrays: the heap leaves under one scikit-learn leaf carry different actions"
        )
    regressor = isinstance(tree, DecisionTreeRegressor)
    if regressor != arrays.is_regressor:
        raise GailjaxError("arrays: a classifier's arrays for a regressor, or the other way round")
    if regressor and not np.all(np.isfinite(leaf_action)):
        raise GailjaxError("arrays: leaf values must be finite")
    if not regressor and np.any(leaf_action < 0):
        raise GailjaxError("arrays: leaf actions must be >= 0")
    data = tree_to_json(tree)
    if is_oblique(tree):  # the directions may have turned; which features they read may not
        if not np.array_equal(np.asarray(arrays.proj_feature), tree.projection_feature_):
            raise GailjaxError("arrays: the oblique splits read other features than tree's")
        data["projection"]["weight"] = np.asarray(arrays.proj_weight, np.float64).tolist()
    if regressor:  # each leaf's values are its (float32) action values, stored exactly
        values = np.asarray(data["values"], np.float64)
        for node, heap in zip(layout.split_node, layout.split_heap, strict=True):
            data["nodes"]["threshold"][node] = float(threshold[heap])
        for node, actions in zip(layout.leaf_node, actions_of_leaf, strict=True):
            values[node] = actions[0].astype(np.float64)
        data["values"] = values.tolist()
        return tree_from_json(data, source="with_parameters")
    old_classes = np.asarray(data["classes"], np.int64)
    classes = np.union1d(old_classes, leaf_action).astype(np.int64)
    values = np.zeros((len(data["values"]), classes.size))
    values[:, np.searchsorted(classes, old_classes)] = np.asarray(data["values"])
    for node, heap in zip(layout.split_node, layout.split_heap, strict=True):
        data["nodes"]["threshold"][node] = float(threshold[heap])
    for node, actions in zip(layout.leaf_node, actions_of_leaf, strict=True):
        values[node] = 0.0
        values[node, np.searchsorted(classes, actions[0])] = 1.0
    data["classes"] = classes.tolist()
    data["values"] = values.tolist()
    return tree_from_json(data, source="with_parameters")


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


class ObliqueTreeClassifier(DecisionTreeClassifier):
    """A ``DecisionTreeClassifier`` whose splits test weighted sums of a few features.

    ``tree_`` is a scikit-learn tree on the projected features; ``projection_feature_`` and
    ``projection_weight_`` (``[n_directions, k]``) define the projection, and ``n_features_in_``
    is the number of raw features. ``predict``, ``predict_proba``, ``apply`` and
    ``decision_path`` take raw states and project them first.
    """

    def fit(self, X, y, sample_weight=None, check_input=True, projection=None):
        X = np.asarray(X, np.float32)
        if projection is None:
            projection = oblique_directions(X, y, sample_weight)
        self.projection_feature_, self.projection_weight_ = projection
        super().fit(project_states(self, X), y, sample_weight=sample_weight)
        self.n_features_in_ = X.shape[1]
        return self

    def _projected(self, X) -> np.ndarray:
        return np.ascontiguousarray(project_states(self, np.asarray(X, np.float32)))

    def predict_proba(self, X, check_input=True):
        proba = self.tree_.predict(self._projected(X))[:, : self.n_classes_]
        total = proba.sum(axis=1, keepdims=True)
        return proba / np.where(total == 0, 1.0, total)

    def predict(self, X, check_input=True):
        return self.classes_.take(np.argmax(self.tree_.predict(self._projected(X)), axis=1))

    def apply(self, X, check_input=True):
        return self.tree_.apply(self._projected(X))

    def decision_path(self, X, check_input=True):
        return self.tree_.decision_path(self._projected(X))


class ObliqueTreeRegressor(DecisionTreeRegressor):
    """A ``DecisionTreeRegressor`` (continuous actions) whose splits test weighted sums of a few
    features: as :class:`ObliqueTreeClassifier`, with each pair's direction the least-squares
    one of the actions on those features (:func:`oblique_directions` with ``kind="regressor"``).
    """

    def fit(self, X, y, sample_weight=None, check_input=True, projection=None):
        X = np.asarray(X, np.float32)
        if projection is None:
            projection = oblique_directions(X, y, sample_weight, kind="regressor")
        self.projection_feature_, self.projection_weight_ = projection
        super().fit(project_states(self, X), y, sample_weight=sample_weight)
        self.n_features_in_ = X.shape[1]
        return self

    def _projected(self, X) -> np.ndarray:
        return np.ascontiguousarray(project_states(self, np.asarray(X, np.float32)))

    def predict(self, X, check_input=True):
        values = self.tree_.predict(self._projected(X))  # as DecisionTreeRegressor.predict
        return values[:, 0] if self.n_outputs_ == 1 else values[:, :, 0]

    def apply(self, X, check_input=True):
        return self.tree_.apply(self._projected(X))

    def decision_path(self, X, check_input=True):
        return self.tree_.decision_path(self._projected(X))


OBLIQUE_TREES = (ObliqueTreeClassifier, ObliqueTreeRegressor)


def is_oblique(tree) -> bool:
    """Whether ``tree`` (estimator or :class:`TreeArrays`) splits on projected features."""
    if isinstance(tree, TreeArrays):
        return tree.proj_weight is not None
    return isinstance(tree, OBLIQUE_TREES)


def project_states(tree, states) -> np.ndarray:
    """``[N, n_features]`` raw float32 states -> ``[N, n_directions]`` projected features (the
    reference computation; the states themselves for an axis-aligned tree)."""
    x = np.asarray(states, np.float32)
    if not is_oblique(tree):
        return x
    if isinstance(tree, TreeArrays):
        feature, weight = np.asarray(tree.proj_feature), np.asarray(tree.proj_weight)
    else:
        feature, weight = tree.projection_feature_, tree.projection_weight_
    with np.errstate(invalid="ignore", over="ignore"):
        terms = np.where(weight != 0, x[..., feature] * weight, np.float32(0)).astype(np.float32)
        z = terms[..., 0]
        for slot in range(1, feature.shape[1]):
            z = (z + terms[..., slot]).astype(np.float32)
    return np.ascontiguousarray(z, np.float32)


def _project_one(tree: TreeArrays, obs: jax.Array) -> jax.Array:
    """The projected features of ONE observation, as :func:`project_states` computes them."""
    if tree.proj_weight is None:
        return obs
    w = tree.proj_weight
    terms = jnp.where(w != 0, obs[tree.proj_feature] * w, jnp.float32(0))  # [n_directions, k]
    # XLA fuses a multiply and the add after it into one fused multiply-add (rounded once);
    # the reference rounds the product first. An integer identity the compiler cannot see
    # through (x ^ (f >> 31) with feature indices f >= 0) keeps each product its own float32.
    opaque = tree.proj_feature >> 31
    terms = jax.lax.bitcast_convert_type(
        jax.lax.bitcast_convert_type(terms, jnp.int32) ^ opaque, jnp.float32
    )
    z = terms[:, 0]
    for slot in range(1, terms.shape[-1]):
        z = z + terms[:, slot]
    return z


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
    mean = w @ x
    std = np.sqrt(w @ (x - mean) ** 2)
    std = np.where(std > 0, std, 1.0)
    xs = (x - mean) / std
    features = [[i] + [i] * (k - 1) for i in range(d)]
    weights = [[1.0] + [0.0] * (k - 1) for _ in range(d)]
    for combo in combinations(range(d), k) if k >= 2 else ():
        sub = xs[:, combo]
        if kind == "regressor":
            direction = _least_squares_direction(sub, y, w, k)
            features.append(list(combo))
            weights.append(_rounded_direction(direction, std[list(combo)]))
            continue
        within = 1e-6 * np.eye(k)
        between = np.zeros((k, k))
        centre = w @ sub
        for c in np.unique(y):
            in_c = y == c
            wc = w[in_c].sum()
            if wc <= 0:
                continue
            mu = (w[in_c] @ sub[in_c]) / wc
            dev = sub[in_c] - mu
            within += (dev * w[in_c, None]).T @ dev
            between += wc * np.outer(mu - centre, mu - centre)
        values, vectors = np.linalg.eig(np.linalg.solve(within, between))
        if np.max(np.abs(values)) <= 1e-12:  # one class only: no discriminant; the diagonal
            direction = np.ones(k)
        else:
            direction = np.real(vectors[:, int(np.argmax(np.real(values)))])
        direction = direction / std[list(combo)]  # in the features' own units
        direction = direction / np.linalg.norm(direction)
        direction = direction * np.sign(direction[np.argmax(np.abs(direction))])
        features.append(list(combo))
        weights.append([round_significant(w, OBLIQUE_DIGITS) for w in direction])
    return np.asarray(features, np.int32), np.asarray(weights, np.float32)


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


def split_feature_names(tree, feature_names: Sequence[str] | None) -> list[str]:
    """What each split feature of ``tree`` reads as: the raw feature names for an axis-aligned
    tree, ``"0.94 pole angle + 0.34 pole angular velocity"`` for each oblique direction."""
    n_raw = tree.n_features if isinstance(tree, TreeArrays) else tree.n_features_in_
    names = list(feature_names) if feature_names is not None else [f"x[{i}]" for i in range(n_raw)]
    if not is_oblique(tree):
        return names
    if isinstance(tree, TreeArrays):
        feature, weight = np.asarray(tree.proj_feature), np.asarray(tree.proj_weight)
    else:
        feature, weight = tree.projection_feature_, tree.projection_weight_
    out = []
    for fs, ws in zip(feature, weight, strict=True):
        terms = [(float(w), names[int(f)]) for f, w in zip(fs, ws, strict=True) if w != 0]
        if len(terms) == 1 and terms[0][0] == 1.0:
            out.append(terms[0][1])
            continue
        text = ""
        for i, (w, name) in enumerate(terms):
            magnitude = f"{abs(w):.{OBLIQUE_DIGITS}g} {name}"
            if i == 0:
                text = f"-{magnitude}" if w < 0 else magnitude
            else:
                text += f" {'-' if w < 0 else '+'} {magnitude}"
        out.append(text or "0")
    return out


def drawable(tree, feature_names: Sequence[str] | None):
    """``(estimator, names)``: ``tree`` as scikit-learn's ``plot_tree`` reads it, with a name
    for each feature its splits test (:func:`split_feature_names`). An axis-aligned tree is
    itself; an oblique one (classifier or regressor) becomes a plain scikit-learn tree of the
    same nodes on its projected features, which outnumber the raw feature names."""
    names = split_feature_names(tree, feature_names)
    if not is_oblique(tree):
        return tree, names
    plain = (
        DecisionTreeRegressor if isinstance(tree, DecisionTreeRegressor) else DecisionTreeClassifier
    )
    inner = plain().set_params(**tree.get_params())
    inner.__dict__.update({**tree.__dict__, "n_features_in_": len(names)})
    return inner, names


def _projection_fields(tree) -> dict:
    """The :class:`TreeArrays` projection fields of a fitted estimator (none if axis-aligned)."""
    if not is_oblique(tree):
        return {}
    return {
        "proj_feature": jax.device_put(np.array(tree.projection_feature_, np.int32)),
        "proj_weight": jax.device_put(np.array(tree.projection_weight_, np.float32)),
    }


def _projection_to_json(tree) -> dict:
    if not is_oblique(tree):
        return {}
    return {
        "projection": {
            "n_features": int(tree.n_features_in_),
            "feature": np.asarray(tree.projection_feature_).tolist(),
            "weight": [[float(w) for w in row] for row in tree.projection_weight_],
        }
    }


def _oblique_from_json(estimator, data: dict, bad):
    if "projection" not in data:
        return estimator
    try:
        p = data["projection"]
        n_raw = json_int(p["n_features"], "projection.n_features", bad)
        feature = json_array(p["feature"], 2, "iu", "projection.feature", bad)
        weight = json_array(p["weight"], 2, "iuf", "projection.weight", bad).astype(np.float32)
    except (KeyError, TypeError) as err:
        raise bad(f"projection: {err}") from err
    if np.any(feature < 0) or np.any(feature >= n_raw):
        raise bad("projection: features, weights or their count out of range")
    feature = feature.astype(np.int32)
    if (
        feature.ndim != 2
        or feature.shape != weight.shape
        or feature.shape[0] != estimator.tree_.n_features
        or np.any(feature < 0)
        or np.any(feature >= n_raw)
        or not np.all(np.isfinite(weight))
    ):
        raise bad("projection: features, weights or their count out of range")
    regressor = isinstance(estimator, DecisionTreeRegressor)
    oblique = ObliqueTreeRegressor() if regressor else ObliqueTreeClassifier()
    oblique.set_params(**estimator.get_params())
    oblique.__dict__.update(estimator.__dict__)
    oblique.projection_feature_, oblique.projection_weight_ = feature, weight
    oblique.n_features_in_ = n_raw
    return oblique
