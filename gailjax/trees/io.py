"""The tree as data (JSON): ONE format, ``gailjax.tree/2``, written by :func:`to_json` and read
by :func:`read`, without running any code (unlike a pickle), so a shared results folder is safe.

An extract's ``tree.json`` and ``gailjax export --format json`` are this one format. A file holds:

- ``format``: ``"gailjax.tree/2"``;
- the fitted estimator's state (:func:`estimator_state`: ``kind``, ``params``, ``n_features``
  (its split features, projected if oblique), ``classes`` or ``n_outputs``, ``max_depth`` (the
  depth it reached), ``nodes``, ``values`` and, if oblique, ``projection``), absent only where
  the file was written from compiled arrays alone;
- ``env``, ``feature_names``, ``action_names``: what the tree is for (null where not known:
  an extract's tree.json leaves them to its results.json);
- ``rule`` and ``arrays``: the compiled :class:`~gailjax.trees.TreeArrays` (``max_depth``,
  ``n_features``, ``n_leaves``, ``feature``, ``threshold`` (float32 values, which JSON numbers
  carry exactly; null for filler), ``is_split``, ``leaf_action`` and, if oblique,
  ``proj_feature`` and ``proj_weight``), for readers with no scikit-learn;
- ``tree``: the same tree nested and named, for people (not read back).

:func:`read` checks every field it reads and, where both are there, that the arrays are the
estimator's compiled form bit for bit; it gives back the estimator (or None) and the arrays. It
also reads the two formats before this one: ``gailjax.tree/1`` (a tree.json: the estimator's
state alone) and ``gailjax.tree-arrays/1`` (``gailjax export --format json``: the arrays alone,
at the top level, with names).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import numpy as np
from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor

from gailjax.checks import MAX_DEPTH, check_depth
from gailjax.errors import GailjaxError, GailjaxTypeError
from gailjax.files import json_array, json_int
from gailjax.trees.arrays import KINDS, SKLEARN_TREES, TreeArrays, compile_tree, is_oblique
from gailjax.trees.fit import ObliqueTreeClassifier, ObliqueTreeRegressor
from gailjax.trees.text import LeafNode, split_feature_names, walk

TREE_FORMAT = "gailjax.tree/2"
OLD_TREE_FORMAT = "gailjax.tree/1"  # tree.json before 2: the estimator's state alone
OLD_EXPORT_FORMAT = "gailjax.tree-arrays/1"  # `export --format json` before: the arrays alone
FORMATS = (TREE_FORMAT, OLD_TREE_FORMAT, OLD_EXPORT_FORMAT)  # what read() reads
RULE = "go left iff float32(obs[feature]) <= threshold (a float32 value)"
# the top-level fields of the estimator's state: any one of them means the file holds it
_STATE_FIELDS = ("kind", "params", "n_features", "classes", "n_outputs", "max_depth", "nodes")
_STATE_FIELDS += ("values", "projection")


class TreeFile(NamedTuple):
    """What :func:`read` found in a tree file."""

    estimator: DecisionTreeClassifier | DecisionTreeRegressor | None  # None: arrays alone
    arrays: TreeArrays
    env: Any  # as the file says (gailjax.export checks them against the tree)
    feature_names: Any
    action_names: Any
    format: str


def to_json(
    tree: TreeArrays | DecisionTreeClassifier | DecisionTreeRegressor,
    feature_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    *,
    env_name: str | None = None,
) -> dict:
    """THE tree file (``gailjax.tree/2``) of a fitted estimator (or of compiled arrays alone),
    as plain JSON data: the estimator's state, the compiled arrays, the names and a nested
    readable tree. :func:`read` gives back the estimator and arrays bit for bit."""
    if isinstance(tree, SKLEARN_TREES):
        state = estimator_state(tree)  # checks that it is fitted
        arrays = compile_tree(tree)
    elif isinstance(tree, TreeArrays):
        state, arrays = {}, tree
    else:
        raise GailjaxTypeError(
            f"tree: expected TreeArrays or a fitted DecisionTreeClassifier or "
            f"DecisionTreeRegressor, got {type(tree)}"
        )
    feature_names = None if feature_names is None else [str(n) for n in feature_names]
    action_names = None if action_names is None else [str(n) for n in action_names]
    if feature_names is not None and len(feature_names) != arrays.n_features:
        raise GailjaxError(
            f"feature_names: {len(feature_names)} names for a tree on {arrays.n_features} features"
        )
    return {
        "format": TREE_FORMAT,
        **state,
        "env": env_name,
        "feature_names": feature_names,
        "action_names": action_names,
        "rule": RULE,
        "arrays": _arrays_to_json(arrays),
        "tree": _readable(arrays, feature_names, action_names),
    }


def read(data, source: str = "tree") -> TreeFile:
    """THE reader of tree files (this format and the two before it), checked field by field: a
    damaged or crafted file gets a one-line error naming ``source``, never a half-built tree."""

    def bad(why):
        return GailjaxError(f"{source}: not a gailjax tree file ({why})")

    form = data.get("format") if isinstance(data, dict) else None
    if not isinstance(form, str) or form not in FORMATS:
        raise bad(
            f"expected format {TREE_FORMAT!r} (or an older {OLD_TREE_FORMAT!r} or "
            f"{OLD_EXPORT_FORMAT!r})"
        )
    names = (data.get("env"), data.get("feature_names"), data.get("action_names"))
    if form == OLD_EXPORT_FORMAT:  # the arrays at the top level
        return TreeFile(None, arrays_from_json(data, bad), *names, form)
    if form == OLD_TREE_FORMAT:  # the estimator alone; its names were in results.json
        estimator = estimator_from_state(data, bad)
        return TreeFile(estimator, _compiled(estimator, bad), None, None, None, form)
    if not isinstance(data.get("arrays"), dict):
        raise bad("arrays: expected a table of the compiled arrays")
    arrays = arrays_from_json(data["arrays"], bad, "arrays.")
    if not any(name in data for name in _STATE_FIELDS):
        return TreeFile(None, arrays, *names, form)
    estimator = estimator_from_state(data, bad)
    compiled = _compiled(estimator, bad)
    _check_same(compiled, arrays, bad)
    return TreeFile(estimator, compiled, *names, form)


def tree_to_json(tree: DecisionTreeClassifier | DecisionTreeRegressor) -> dict:
    """A fitted tree as its tree file (:func:`to_json` with no names): what an extract writes
    as ``tree.json``; :func:`tree_from_json` rebuilds an estimator that predicts, prints and
    plots exactly as the original."""
    if not isinstance(tree, SKLEARN_TREES):
        raise GailjaxTypeError(
            f"tree: expected a fitted DecisionTreeClassifier or DecisionTreeRegressor, got "
            f"{type(tree)}"
        )
    return to_json(tree)


def tree_from_json(data, source: str = "tree") -> DecisionTreeClassifier | DecisionTreeRegressor:
    """The estimator of a tree file (:func:`read`), checked field by field."""
    estimator = read(data, source).estimator
    if estimator is None:
        raise GailjaxError(
            f"{source}: not a gailjax tree file with an estimator (it holds the compiled arrays "
            "alone; gailjax.trees.read(data).arrays reads them)"
        )
    return estimator


def _compiled(estimator, bad) -> TreeArrays:
    try:
        return compile_tree(estimator)
    except GailjaxError as err:  # e.g. params.max_depth beyond what gailjax compiles
        raise bad(str(err)) from None


# --- the compiled arrays --------------------------------------------------------------------


def _arrays_to_json(arrays: TreeArrays) -> dict:
    is_split = np.asarray(arrays.is_split)
    out = {
        "max_depth": arrays.max_depth,
        "n_features": arrays.n_features,
        "n_leaves": arrays.n_leaves,
        "feature": np.asarray(arrays.feature).tolist(),
        # a real split's float32 threshold; null for filler (compiled as +inf: always left)
        "threshold": [
            float(t) if split else None
            for t, split in zip(np.asarray(arrays.threshold, np.float32), is_split, strict=True)
        ],
        "is_split": is_split.tolist(),
        "leaf_action": np.asarray(arrays.leaf_action).tolist(),  # float32 values, exactly
    }
    if is_oblique(arrays):
        out["proj_feature"] = np.asarray(arrays.proj_feature).tolist()
        out["proj_weight"] = np.asarray(arrays.proj_weight, np.float32).tolist()
    return out


def _float32s(value, ndim: int, what: str, bad) -> np.ndarray:
    """A JSON array of finite float32 values, exactly (as :func:`_arrays_to_json` wrote them)."""
    x64 = json_array(value, ndim, "iuf", what, bad).astype(np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        x32 = x64.astype(np.float32)
    if not np.all(np.isfinite(x32)) or np.any(x32.astype(np.float64) != x64):
        raise bad(f"{what}: expected finite float32 values")
    return x32


def arrays_from_json(data: dict, bad, prefix: str = "") -> TreeArrays:
    """The :class:`~gailjax.trees.TreeArrays` of a file's arrays (``prefix`` names where they
    are), bit for bit, checked; ``bad(why)`` makes the error. Long because each field is
    checked in turn, each check naming its field."""
    fields = ("max_depth", "n_features", "feature", "is_split", "threshold", "leaf_action")
    missing = [prefix + name for name in fields if name not in data]
    if missing:
        raise bad(f"missing or malformed field: {missing} missing")
    try:
        depth = check_depth(json_int(data["max_depth"], f"{prefix}max_depth", bad))
    except GailjaxError as err:
        raise bad(str(err)) from None
    n_features = json_int(data["n_features"], f"{prefix}n_features", bad)
    feature = json_array(data["feature"], 1, "iu", f"{prefix}feature", bad).astype(np.int64)
    is_split = json_array(data["is_split"], 1, "b", f"{prefix}is_split", bad)
    raw = data["threshold"]
    if not isinstance(raw, list) or not all(
        t is None
        or isinstance(t, float)
        or (isinstance(t, int) and not isinstance(t, bool) and abs(t) < 2**1024)  # a float64
        for t in raw
    ):
        raise bad(f"{prefix}threshold: expected a list of numbers and nulls (filler)")
    filler = np.asarray([t is None for t in raw], bool)
    threshold64 = np.asarray([np.inf if t is None else t for t in raw], np.float64)
    leaf_raw = data["leaf_action"]
    if isinstance(leaf_raw, list) and leaf_raw and isinstance(leaf_raw[0], list):  # regressor
        leaf_action = _float32s(leaf_raw, 2, f"{prefix}leaf_action", bad)
    else:
        leaf = json_array(leaf_raw, 1, "iu", f"{prefix}leaf_action", bad)
        with np.errstate(over="ignore"):
            leaf_action = leaf.astype(np.int32)
        if not np.array_equal(leaf_action, leaf):
            raise bad(f"{prefix}leaf_action: a value out of range")
    n_splits = 2**depth - 1
    if (
        feature.shape != (n_splits,)
        or threshold64.shape != (n_splits,)
        or is_split.shape != (n_splits,)
        or leaf_action.shape[:1] != (n_splits + 1,)
    ):
        raise bad(f"arrays do not have the shapes of a depth-{depth} tree")
    if is_split.dtype != bool or n_features < 1:
        raise bad("is_split must be booleans and n_features >= 1")
    projection = _projection_arrays(data, n_features, bad, prefix)
    n_columns = n_features if projection is None else projection[0].shape[0]
    if np.any(feature < 0) or np.any(feature >= n_columns):
        raise bad("features out of range")
    if np.any(filler == is_split):
        raise bad("a threshold is null exactly where is_split is false (filler)")
    parent_is_filler = ~is_split[(np.arange(1, n_splits) - 1) // 2]
    if np.any(is_split[1:] & parent_is_filler):
        raise bad("is_split: a real split below a filler split")
    with np.errstate(over="ignore"):
        threshold = threshold64.astype(np.float32)
    real = threshold[is_split]
    if not np.all(np.isfinite(real)) or np.any(real.astype(np.float64) != threshold64[is_split]):
        raise bad("thresholds must be finite float32 values")
    extra = {}
    if projection is not None:
        extra = {"proj_feature": jax.device_put(projection[0])}
        extra["proj_weight"] = jax.device_put(projection[1])
    return TreeArrays(
        feature=jax.device_put(feature.astype(np.int32)),
        threshold=jax.device_put(threshold),
        is_split=jax.device_put(is_split),
        leaf_action=jax.device_put(leaf_action),
        n_features=n_features,
        **extra,
    )


def _projection_arrays(data: dict, n_features: int, bad, prefix: str):
    """``(proj_feature int32, proj_weight float32)`` of an oblique tree's arrays, or None."""
    if "proj_feature" not in data and "proj_weight" not in data:
        return None
    if "proj_feature" not in data or "proj_weight" not in data:
        raise bad(f"{prefix}proj_feature, {prefix}proj_weight: expected both or neither")
    feature = json_array(data["proj_feature"], 2, "iu", f"{prefix}proj_feature", bad)
    weight = _float32s(data["proj_weight"], 2, f"{prefix}proj_weight", bad)
    if feature.shape != weight.shape or np.any(feature < 0) or np.any(feature >= n_features):
        raise bad(f"{prefix}proj_feature: features, weights or their count out of range")
    return feature.astype(np.int32), weight


def _check_same(compiled: TreeArrays, arrays: TreeArrays, bad) -> None:
    """The arrays a file carries are its estimator's compiled form, bit for bit."""
    fields = ("feature", "is_split", "leaf_action", "proj_feature", "proj_weight")
    pairs = [(f, getattr(compiled, f), getattr(arrays, f)) for f in fields]
    bits = [np.asarray(a.threshold).view(np.uint32) for a in (compiled, arrays)]
    pairs.append(("threshold", *bits))  # bit for bit: the float32 values themselves
    for name, ours, theirs in pairs:
        ours = None if ours is None else np.asarray(ours)
        theirs = None if theirs is None else np.asarray(theirs)
        same = (ours is None) == (theirs is None) and (
            ours is None or (ours.dtype == theirs.dtype and np.array_equal(ours, theirs))
        )
        if not same:
            raise bad(f"arrays.{name}: not the compiled form of the file's nodes")
    if compiled.n_features != arrays.n_features:
        raise bad("arrays.n_features: not the compiled form of the file's nodes")


def _readable(arrays: TreeArrays, feature_names, action_names) -> dict:
    """The tree nested and named (from :func:`~gailjax.trees.text.walk`), for people."""
    split_names = split_feature_names(arrays, feature_names)  # weighted sums if oblique

    def nested(node):
        if isinstance(node, LeafNode):
            if isinstance(node.action, tuple):  # a regressor's leaf: its action values
                return {"action": list(node.action)}
            a = node.action
            known = action_names is not None and 0 <= a < len(action_names)
            return {"action": a, "action_name": action_names[a] if known else f"action {a}"}
        return {
            "feature": node.feature,
            "feature_name": split_names[node.feature],
            "threshold": node.threshold,
            "left": nested(node.left),  # taken iff float32(obs[feature]) <= threshold
            "right": nested(node.right),
        }

    return nested(walk(arrays))


# --- the estimator's state ------------------------------------------------------------------


def estimator_state(tree: DecisionTreeClassifier | DecisionTreeRegressor) -> dict:
    """A fitted tree's state as plain JSON data: its kind, parameters, classes (a
    classifier's) and every node (with its class weights, or a regressor's values per output);
    the fields :func:`to_json` writes at the top of a tree file, and all a ``gailjax.tree/1``
    file held. :func:`estimator_from_state` rebuilds an estimator that predicts, prints and
    plots exactly as the original."""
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
        "kind": "classifier",
        "params": params,
        "n_features": int(tree.tree_.n_features),  # of the split features (projected if oblique)
        "classes": [int(c) for c in tree.classes_],
        "max_depth": int(state["max_depth"]),
        "nodes": {name: nodes[name].tolist() for name in nodes.dtype.names},
        "values": np.asarray(state["values"])[:, 0, :].tolist(),
        **_projection_to_json(tree),
    }


def estimator_from_state(data: dict, bad) -> DecisionTreeClassifier | DecisionTreeRegressor:
    """The estimator whose :func:`estimator_state` ``data`` holds, checked field by field;
    ``bad(why)`` makes the error (never a half-built tree). Long because each of scikit-learn's
    fields is checked in turn against the others before the estimator is built."""
    from sklearn.tree._tree import NODE_DTYPE, Tree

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
