"""Prediction: THE walk (:func:`leaf_index`) of a compiled tree, its batch and device paths,
and the tree as a :class:`~gailjax.policies.Policy`.

Prediction is ``depth`` steps of index arithmetic on the heap, ``node = 2 node + 1 +
(x[f] > t)``, with no branches and no child pointers; an oblique tree projects the state first
(:func:`_project_one`, the same float32 operations as
:func:`gailjax.trees.fit.project_states`).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor

from gailjax import spaces
from gailjax.checks import check_states
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.policies import Policy
from gailjax.trees import walks
from gailjax.trees.arrays import SKLEARN_TREES, TreeArrays, compile_tree
from gailjax.trees.walks import SELECT_WALK_LIMIT as SELECT_WALK_LIMIT


def leaf_index(tree: TreeArrays, obs: jax.Array) -> jax.Array:
    """THE walk: the heap leaf (``0 .. 2**d - 1``) ONE observation ``[n_features]`` reaches,
    ``node = 2 node + 1 + (x[f] > t)`` for ``d`` steps; jittable, vmap it for batches.

    It takes one of three forms (:func:`walk_form`), the one :func:`gailjax.trees.walks.form`
    gives for the tree's depth and columns (the path form up to depth 6, the gathers deeper,
    unless ``GAILJAX_TREE_WALK`` says otherwise); all compare the same float32
    ``x > t``, so all reach the same leaf for every state, NaN and +-inf included."""
    return _walk(tree, obs)[1]


def _walk(tree: TreeArrays, obs: jax.Array) -> tuple[str, jax.Array]:
    """The form :func:`leaf_index` takes for ``tree`` and the leaf it reaches."""
    chex.assert_shape(obs, (tree.n_features,))  # one state (trace time); vmap for batches
    obs = _project_one(tree, obs)  # oblique trees: the projection in front of the walk
    name = walks.form(tree.max_depth, obs.shape[-1])
    return name, walk_form(name, tree, obs)


def walk_form(name: str, tree: TreeArrays, obs: jax.Array) -> jax.Array:
    """The walk in form ``name`` on an (already projected) observation.

    ``"gather"``: each step reads ``obs[feature[node]]`` and ``threshold[node]``.
    ``"select"``: each step takes the feature a split reads from the state's features by
    ``where`` on its index, and the step by ``where`` on the node, so under ``vmap`` the whole
    walk is element-wise over columns and XLA fuses it into one loop over the states instead of
    a gather per step; its program grows with (splits x columns).
    ``"path"``: element-wise too, but each level first picks the feature index and threshold of
    the split the state has reached, by ``where`` on its go-right bits so far (``2**level - 1``
    selections each), then that one column and makes one comparison; its program grows with
    (splits + depth x columns), so it does less per state than ``"select"`` on deeper trees.
    Each form has its lookup of the leaf's action (:func:`leaf_action_form`); all three compare
    the same float32 ``x > t`` and reach the same leaf."""
    n_splits, n_columns = tree.feature.shape[-1], obs.shape[-1]
    node = jnp.int32(0)
    if name == "gather":
        for _ in range(tree.max_depth):
            go_right = obs[tree.feature[node]] > tree.threshold[node]
            node = 2 * node + 1 + go_right.astype(jnp.int32)
        return node - n_splits
    columns = [obs[j] for j in range(n_columns)]
    if name == "path":
        path: list[jax.Array] = []  # the go-right bits so far, the root's first
        leaf = jnp.int32(0)
        for level in range(tree.max_depth):
            splits = range(2**level - 1, 2 ** (level + 1) - 1)  # the splits of this level
            f = _by_path(path, [tree.feature[k] for k in splits])
            t = _by_path(path, [tree.threshold[k] for k in splits])
            x = columns[0]
            for j in range(1, n_columns):
                x = jnp.where(f == j, columns[j], x)
            path.append(x > t)
            leaf = 2 * leaf + path[-1].astype(jnp.int32)
        return leaf
    for level in range(tree.max_depth):
        go_right = jnp.bool_(False)
        for k in range(2**level - 1, 2 ** (level + 1) - 1):  # the splits of this level
            x = columns[0]
            for j in range(1, n_columns):
                x = jnp.where(tree.feature[k] == j, columns[j], x)
            go_right = go_right | ((node == k) & (x > tree.threshold[k]))
        node = 2 * node + 1 + go_right.astype(jnp.int32)
    return node - n_splits


def _by_path(path: list[jax.Array], values: list) -> jax.Array:
    """``values[i]`` where ``i`` is the number the bits ``path`` (most significant first) spell:
    ``len(values) - 1`` selections, the last bit's first."""
    for right in reversed(path):
        values = [jnp.where(right, values[i + 1], values[i]) for i in range(0, len(values), 2)]
    return values[0]


def leaf_action_form(name: str, tree: TreeArrays, leaf: jax.Array) -> jax.Array:
    """``tree.leaf_action[leaf]`` in form ``name`` (the walk's, :func:`walk_form`).

    ``"gather"`` reads the row. ``"select"`` and ``"path"`` pick it with ``where`` on the leaf's
    bits (``2**d - 1`` selections), so under ``vmap`` the walk and the lookup stay one
    element-wise loop: XLA's CPU gather is a scalar loop, and one gather after the select walk
    made the whole batch about 7x slower (``benchmarks/tree_predict.py``)."""
    if name == "gather":
        return tree.leaf_action[leaf]
    d = tree.max_depth
    bits = [(leaf >> (d - 1 - level)) & 1 == 1 for level in range(d)]
    return _by_path(bits, [tree.leaf_action[i] for i in range(tree.leaf_action.shape[0])])


def predict_one(tree: TreeArrays, obs: jax.Array) -> jax.Array:
    """The tree's action for ONE observation ``[n_features]``: an int32 index (classifier) or
    float32 values ``[action_dim]`` (regressor); jittable, vmap it for batches."""
    name, leaf = _walk(tree, obs)
    return leaf_action_form(name, tree, leaf)


_predict_rows = jax.vmap(predict_one, in_axes=(None, 0))
_leaf_index_rows = jax.vmap(leaf_index, in_axes=(None, 0))


def _in_even_rows(rows, tree: TreeArrays, states: jax.Array) -> jax.Array:
    """``rows(tree, states)``, an odd number of states as an even one and the last on its own:
    XLA's CPU loop over an odd count of states is not vectorised (2**20 - 3 states: 12.9 ms
    against 2.2 ms split so, one interleaved run; every even count measured vectorises)."""
    n = states.shape[0]
    if n % 2 == 0 or n == 1:
        return rows(tree, states)
    return jnp.concatenate([rows(tree, states[: n - 1]), rows(tree, states[n - 1 :])])


def predict_batch(tree: TreeArrays, states: jax.Array) -> jax.Array:
    """The tree's actions for ``[N, n_features]`` observations; jittable."""
    return _in_even_rows(_predict_rows, tree, states)


_predict_batch_jit = jax.jit(predict_batch)
_leaf_index_batch_jit = jax.jit(partial(_in_even_rows, _leaf_index_rows))

INT_MARK = np.iinfo(np.int32).min  # what a state holding NaN gets from the checked programs


def _marking_nan(fn):
    """``fn(tree, obs)`` (one observation) as a jitted batch program whose output marks each
    state that holds a NaN: :data:`INT_MARK` for an integer output, NaN for a float one.

    The NaN test rides in the walk's one loop over the states (XLA fuses it into the same
    element-wise loop), so the public path does not read the states a second time for it, as a
    separate scan would (numpy's ``max``, or a reduction in the program: a second loop)."""

    def one(tree: TreeArrays, obs: jax.Array) -> jax.Array:
        out = fn(tree, obs)
        nan = obs[0] != obs[0]
        for j in range(1, obs.shape[-1]):
            nan = nan | (obs[j] != obs[j])
        mark = jnp.nan if jnp.issubdtype(out.dtype, jnp.floating) else INT_MARK
        return jnp.where(nan, jnp.asarray(mark, out.dtype), out)

    return jax.jit(jax.vmap(one, in_axes=(None, 0)))


_predict_marked_jit = _marking_nan(predict_one)
_leaf_index_marked_jit = _marking_nan(leaf_index)


def _may_hold_nan(out: np.ndarray) -> bool:
    """Whether a marked output holds a mark: a NaN state, or (for an integer output) an action
    that happens to equal :data:`INT_MARK`, which the caller tells apart by checking the states."""
    if not out.size:
        return False
    if np.issubdtype(out.dtype, np.floating):
        return bool(np.isnan(out.max()))  # a max propagates NaN
    return bool(out.min() == INT_MARK)


def _checked(tree, states) -> tuple[TreeArrays, np.ndarray, bool]:
    """The compiled tree and the states as float32 ``[N, n_features]``, all but the NaN check,
    which the marked programs do (:func:`_marked`)."""
    if isinstance(tree, SKLEARN_TREES):
        tree = compile_tree(tree)
    if not isinstance(tree, TreeArrays):
        raise GailjaxTypeError(
            f"tree: expected TreeArrays or a fitted DecisionTreeClassifier or "
            f"DecisionTreeRegressor, got {type(tree).__name__}"
        )
    states = check_states(
        states, name="states", allow_inf=True, n_features=tree.n_features, nan=False
    )
    single = states.ndim == 1
    return tree, states[None] if single else states, single


def _marked(jitted, tree: TreeArrays, batch: np.ndarray, states) -> np.ndarray:
    """``jitted`` (a :func:`_marking_nan` program) on the checked ``batch``; where its output
    holds a mark, the full check of ``states`` raises the NaN error (or, when no state holds a
    NaN, finds the marks to be actions: the output stands)."""
    out = _batch_on_device(jitted, tree, batch)
    if _may_hold_nan(out):
        check_states(states, name="states", allow_inf=True, n_features=tree.n_features)
    return out


ALIGN = 64  # bytes: the CPU backend uses a host array's memory as is from this alignment
PIECE_ROWS = 1 << 16  # the smallest piece of a large batch used in place


def _batch_on_device(jitted, tree: TreeArrays, batch: np.ndarray) -> np.ndarray:
    """``jitted(tree, batch)`` as numpy, from numpy states, without a host->device copy of
    the bulk and with few compiled shapes.

    The body of a large batch, from its first row on a 64-byte boundary (numpy's large arrays
    usually start 16 bytes past a page), is used in place: a multiple of :data:`PIECE_ROWS`
    rows, a row count XLA vectorises well (an odd count does not: :func:`_in_even_rows`), and
    few compiled shapes. The rows before and after it are copied into one zero-padded array of
    a power-of-two size (at least 64 rows), so any N runs at most two programs. An array that
    cannot be aligned (a row stride that is no multiple of 4 bytes) is copied first. The result
    is a new, writable array, as scikit-learn's is.
    """
    batch = np.ascontiguousarray(batch)
    n = batch.shape[0]
    skip = _rows_to_alignment(batch) if n >= PIECE_ROWS else 0  # small: copied whole anyway
    if n >= PIECE_ROWS and (batch.ctypes.data + skip * batch.strides[0]) % ALIGN:
        batch, skip = _aligned_copy(batch), 0
    body = (n - skip) // PIECE_ROWS * PIECE_ROWS if n - skip >= PIECE_ROWS else 0
    skip = skip if body else 0  # a small batch is copied whole into the padded array
    end = skip + body
    # numpy straight into the jitted program: on the CPU backend its C++ dispatch uses a
    # C-contiguous float32 array aligned to 64 bytes in place, and costs ~0.1-0.25 ms less per
    # call than jax.device_put first (measured); the result is read before returning, so the
    # alias ends there
    body_out = jitted(tree, np.ascontiguousarray(batch[skip:end])) if body else None
    rest_rows = n - body
    if body and not rest_rows:
        return np.array(body_out)
    padded = np.zeros((max(64, 1 << (rest_rows - 1).bit_length()),) + batch.shape[1:], batch.dtype)
    padded[:skip], padded[skip:rest_rows] = batch[:skip], batch[end:]
    rest = np.asarray(jitted(tree, padded))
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
    out = _marked(_predict_marked_jit, tree, batch, states)
    if tree.is_regressor and out.shape[-1] == 1:
        out = out[:, 0]
    return out[0] if single else out


def leaf_indices(tree: TreeArrays | DecisionTreeClassifier | DecisionTreeRegressor, states):
    """The heap leaf each state reaches, checked like :func:`predict`:
    ``tree.leaf_action[leaf_indices(tree, s)] == predict(tree, s)``, and each index is the
    ``heap_leaf`` of one of :func:`leaves`' entries."""
    tree, batch, single = _checked(tree, states)
    out = _marked(_leaf_index_marked_jit, tree, batch, states)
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
