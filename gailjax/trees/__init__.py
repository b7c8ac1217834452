"""Decision trees: fit with scikit-learn, compile to fixed-shape JAX arrays, predict, read, store.

One package in five rooms, each with its test file:

- :mod:`~gailjax.trees.arrays`: :class:`TreeArrays` (the tree as a complete binary heap of
  fixed shape) and :func:`compile_tree`;
- :mod:`~gailjax.trees.predict`: THE walk (:func:`leaf_index`), batch prediction on device,
  :func:`as_policy`;
- :mod:`~gailjax.trees.fit`: :func:`fit` (axis-aligned or oblique, classifier or regressor) and
  the oblique estimators;
- :mod:`~gailjax.trees.text`: THE reading (:func:`walk`, a nested tree), :func:`rules`,
  :func:`leaves`;
- :mod:`~gailjax.trees.io`: the one JSON tree format (``gailjax.tree/2``), its writer and its
  reader.

Every name is re-exported here: ``gailjax.trees.fit`` and ``gailjax.trees.predict`` are the
functions (the rooms of the same names: ``importlib.import_module("gailjax.trees.predict")``).
``heap_layout``, ``HeapLayout`` and ``with_parameters`` moved to
:mod:`gailjax.refinement.parameters` (the refinement they serve); they are still found here.
"""

from sklearn.tree import DecisionTreeClassifier, DecisionTreeRegressor

from gailjax.checks import check_depth
from gailjax.settings import PAPER_CCP_ALPHA
from gailjax.trees.arrays import (
    KINDS,
    SKLEARN_TREES,
    TreeArrays,
    capacity,
    compile_tree,
    float32_floor,
    is_oblique,
)
from gailjax.trees.fit import (
    MAX_FEATURES_PER_SPLIT,
    OBLIQUE_DIGITS,
    OBLIQUE_TREES,
    ObliqueTreeClassifier,
    ObliqueTreeRegressor,
    check_split,
    fit,
    node_directions,
    oblique_directions,
    project_states,
    round_significant,
)
from gailjax.trees.io import (
    OLD_EXPORT_FORMAT,
    OLD_TREE_FORMAT,
    TREE_FORMAT,
    TreeFile,
    read,
    to_json,
    tree_from_json,
    tree_to_json,
)
from gailjax.trees.predict import (
    SELECT_WALK_LIMIT,
    _predict_batch_jit,
    as_policy,
    leaf_index,
    leaf_indices,
    predict,
    predict_batch,
    predict_one,
)
from gailjax.trees.text import (
    Leaf,
    LeafNode,
    Split,
    drawable,
    leaves,
    rules,
    split_feature_names,
    walk,
)

_MOVED = {"heap_layout", "HeapLayout", "with_parameters"}  # to gailjax.refinement.parameters


def __getattr__(name: str):
    if name in _MOVED:  # imported on first use: refinement imports this package
        from gailjax.refinement import parameters

        return getattr(parameters, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "KINDS",
    "MAX_FEATURES_PER_SPLIT",
    "OBLIQUE_DIGITS",
    "OBLIQUE_TREES",
    "OLD_EXPORT_FORMAT",
    "OLD_TREE_FORMAT",
    "PAPER_CCP_ALPHA",
    "SELECT_WALK_LIMIT",
    "SKLEARN_TREES",
    "TREE_FORMAT",
    "DecisionTreeClassifier",
    "DecisionTreeRegressor",
    "Leaf",
    "LeafNode",
    "ObliqueTreeClassifier",
    "ObliqueTreeRegressor",
    "Split",
    "TreeArrays",
    "TreeFile",
    "_predict_batch_jit",
    "as_policy",
    "capacity",
    "check_depth",
    "check_split",
    "compile_tree",
    "drawable",
    "fit",
    "float32_floor",
    "is_oblique",
    "leaf_index",
    "leaf_indices",
    "leaves",
    "node_directions",
    "oblique_directions",
    "predict",
    "predict_batch",
    "predict_one",
    "project_states",
    "read",
    "round_significant",
    "rules",
    "split_feature_names",
    "to_json",
    "tree_from_json",
    "tree_to_json",
    "walk",
]
