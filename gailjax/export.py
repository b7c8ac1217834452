"""The tree as code and data: dependency-free Python, C and JSON, and a gymnasium policy.

Every form decides exactly as the compiled :class:`~gailjax.trees.TreeArrays` (and so as
scikit-learn, see :mod:`gailjax.trees`): a sample goes left iff ``float32(x[f]) <= t32`` with
``t32`` the tree's float32 threshold.

- C takes ``const float *obs`` and compares in ``float`` against hexadecimal float literals
  (``%a``), which are exact.
- Python compares the input as a float64 against ``T``, the largest float64 whose float32
  rounding is ``<= t32``: with ``m`` the midpoint of ``t32`` and the next float32 up (exact in
  float64), ``T = m`` if ``m`` rounds (half to even) to ``t32``, else the float64 just below
  ``m``. Then ``x <= T`` iff ``float32(x) <= t32`` for every float64 ``x`` (+-inf and values
  beyond float32 range included), with no float32 arithmetic and no numpy.
- JSON is the one tree file format (:mod:`gailjax.trees.io`, ``gailjax.tree/2``, the format of
  an extract's tree.json): the estimator's state, the heap arrays (thresholds as the float32
  values, which JSON numbers carry exactly), names and a nested readable copy;
  :func:`tree_arrays_from_json` reads the arrays back bit for bit.

All read the tree from the same nested reading of the heap (:func:`gailjax.trees.walk`).
``gailjax export RESULTS_DIR --format python|c|json`` (:mod:`gailjax.commands`) writes them
from an extract's tree.json.
"""

from __future__ import annotations

import keyword
import string
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gailjax import spaces, trees
from gailjax.errors import GailjaxError, GailjaxFileNotFoundError, GailjaxTypeError
from gailjax.files import read_json, shown
from gailjax.settings import ALL_ENV_NAMES

EXPORT_FORMAT = trees.TREE_FORMAT  # what --format json writes: the one tree file format


# what a classifier checked without its environment must act in: integer actions >= 0
_ANY_ACTIONS = "any environment"


def _arrays(tree) -> trees.TreeArrays:
    if isinstance(tree, trees.DecisionTreeClassifier) and hasattr(tree, "tree_"):
        spaces.INDEX.check_tree(tree, _ANY_ACTIONS)  # before compiling casts its classes
    if isinstance(tree, trees.SKLEARN_TREES):
        tree = trees.compile_tree(tree)
    if isinstance(tree, trees.TreeArrays):
        if tree.is_regressor:
            raise GailjaxError(
                "tree: export writes classifiers (integer actions) only; a regression tree "
                "(continuous actions) is not yet exported; its rules are in rules.txt and "
                "tree.json holds it as data"
            )
        if tree.proj_weight is not None:
            raise GailjaxError(
                "tree: an oblique tree (splits on weighted sums of features) cannot be exported "
                "yet; export an axis-aligned one (--split axis), or use its rules and tree.json"
            )
        spaces.INDEX.check_tree_arrays(tree, _ANY_ACTIONS)
        return tree
    raise GailjaxTypeError(
        f"tree: expected TreeArrays or a fitted DecisionTreeClassifier, got {type(tree).__name__}"
    )


def _of_result(tree, feature_names=None, action_names=None, env_name=None):
    """``(tree, feature names, action names, env name)``: a :class:`~gailjax.job.Result` of
    :func:`gailjax.extract` gives its tree and, where not given, its environment's names;
    anything else comes back as it is."""
    from gailjax.job import unpack_result

    extraction, result = unpack_result(tree)
    if result is None:
        return tree, feature_names, action_names, env_name
    env = result.env
    return (
        extraction.tree,
        list(env.feature_names) if feature_names is None else feature_names,
        list(env.action_names) if action_names is None else action_names,
        env.name if env_name is None else env_name,
    )


def _name_list(names, what: str) -> list[str] | None:
    """``names`` as a list of strings (None stays None): a string is one name, not a list of
    its letters, and anything else is refused (``what`` names the argument or file)."""
    if names is None:
        return None
    if isinstance(names, (str, bytes)) or not isinstance(names, (Sequence, np.ndarray)):
        raise GailjaxTypeError(
            f"{what}: expected a list of names (strings), got {type(names).__name__} {shown(names)}"
        )
    if not all(isinstance(n, str) for n in names):
        bad = next(n for n in names if not isinstance(n, str))
        raise GailjaxTypeError(
            f"{what}: expected a list of names (strings), found {type(bad).__name__} "
            f"{shown(bad)} in it"
        )
    return list(names)


def _names(arrays: trees.TreeArrays, feature_names, action_names):
    feature_names = _name_list(feature_names, "feature_names")
    action_names = _name_list(action_names, "action_names")
    features = (
        feature_names
        if feature_names is not None
        else [f"x[{i}]" for i in range(arrays.n_features)]
    )
    if len(features) != arrays.n_features:
        raise GailjaxError(
            f"feature_names: {len(features)} names for a tree on {arrays.n_features} features"
        )
    n_actions = int(np.asarray(arrays.leaf_action).max()) + 1
    actions = (
        action_names if action_names is not None else [f"action {a}" for a in range(n_actions)]
    )
    if len(actions) < n_actions:
        raise GailjaxError(
            f"action_names: {len(actions)} names but the tree uses action {n_actions - 1}"
        )
    return [str(f) for f in features], [str(a) for a in actions]


def python_threshold(t32) -> float:
    """The largest float64 ``T`` with ``float32(T) <= t32``: for every float64 ``x``,
    ``x <= T`` iff ``float32(x) <= t32`` (round to nearest, ties to even)."""
    t = np.float32(t32)
    if not np.isfinite(t):
        raise GailjaxError(f"threshold: {t} is not finite")
    with np.errstate(over="ignore"):
        up = np.nextafter(t, np.float32(np.inf))
    if np.isinf(up):  # the largest float32: what rounds to it ends half an ulp above
        mid = float(t) + (float(t) - float(np.nextafter(t, np.float32(-np.inf)))) / 2
    else:
        mid = (float(t) + float(up)) / 2  # exact: two float32 values sum exactly in float64
    with np.errstate(over="ignore"):
        rounds_to_t = np.float32(mid) == t
    return mid if rounds_to_t else float(np.nextafter(mid, -np.inf))


def _short(t32) -> str:
    return f"{float(t32):.6g}"


def _prepared(tree, feature_names, action_names, env_name, function_name: str, language: str):
    """What every code writer starts from: the arrays, the names, the nested tree and the
    environment's name (a Result's where not given)."""
    tree, feature_names, action_names, env_name = _of_result(
        tree, feature_names, action_names, env_name
    )
    arrays = _arrays(tree)
    features, actions = _names(arrays, feature_names, action_names)
    _check_identifier(function_name, language)
    return arrays, features, actions, trees.walk(arrays), env_name


# Generated code holds names from a results folder, which may be anyone's. A name reaches a
# writer's output only through that language's one function (_py_text, _c_text) or, in
# Python, as repr-quoted data; the rest is the writer's own text, numbers and the function
# name, an identifier checked here.

# what the Python module itself defines or calls: a function of that name would replace it
_PYTHON_MODULE_NAMES = frozenset({"FEATURE_NAMES", "ACTION_NAMES", "len", "float", "ValueError"})
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while alignas alignof bool constexpr false nullptr "
    "static_assert thread_local true typeof typeof_unqual asm".split()
)
# C files are often built as C++ (Arduino sketches, C++ projects): its keywords are refused too
_CPP_KEYWORDS = frozenset(
    "and and_eq bitand bitor catch char8_t char16_t char32_t class compl concept const_cast "
    "consteval constinit co_await co_return co_yield decltype delete dynamic_cast explicit "
    "export friend mutable namespace new noexcept not not_eq operator or or_eq private "
    "protected public reinterpret_cast requires static_cast template this throw try typeid "
    "typename using virtual wchar_t xor xor_eq".split()
)


def _check_identifier(name: str, language: str) -> None:
    """``--name`` (``function_name``) is an ASCII identifier that ``language`` ("python" or
    "c") lets the generated file define: not a keyword, nor a name the language reserves or
    the file itself uses."""
    if not (isinstance(name, str) and name.isidentifier() and name.isascii()):
        raise GailjaxError(
            f"--name: {name!r} is not a valid function name (an ASCII identifier: letters, "
            "digits and _, not starting with a digit)"
        )
    why = None
    if language == "python":
        if keyword.iskeyword(name):
            why = "a Python keyword"
        elif name in _PYTHON_MODULE_NAMES:
            why = f"a name the module uses ({', '.join(sorted(_PYTHON_MODULE_NAMES))})"
        elif name.startswith("__") and name.endswith("__"):
            why = "reserved (Python's __special__ names)"
    else:
        if name in _C_KEYWORDS:
            why = "a C keyword"
        elif name in _CPP_KEYWORDS:
            why = "a C++ keyword (C files are often compiled as C++)"
        elif name.startswith("__") or (name[0] == "_" and name[1:2].isupper()):
            why = "reserved (C reserves names that start with __ or _ and a capital letter)"
        elif name == "main":
            why = "reserved (a C program's entry point)"
    if why:
        raise GailjaxError(f"--name: {name!r} is {why}; choose another function name")


# --- Python ---------------------------------------------------------------------------------


def to_python(
    tree,
    feature_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    *,
    env_name: str | None = None,
    function_name: str = "policy",
) -> str:
    """A dependency-free Python module defining ``function_name(obs) -> int``. ``tree``: a
    TreeArrays, a fitted DecisionTreeClassifier, or a :class:`~gailjax.job.Result` (its tree,
    and its environment's names where not given)."""
    arrays, features, actions, root, env_name = _prepared(
        tree, feature_names, action_names, env_name, function_name, "python"
    )
    used = sorted(_used_features(root))
    body: list[str] = []

    def emit(node, depth):
        pad = "    " * depth
        if isinstance(node, trees.LeafNode):
            body.append(f"{pad}return {node.action}  # {_py_text(actions[node.action])}")
            return
        f, t32 = node.feature, np.float32(node.threshold)
        cond = f"x{f} <= {python_threshold(t32)!r}"
        body.append(f"{pad}if {cond}:  # {_py_text(features[f])} <= {_short(t32)}")
        emit(node.left, depth + 1)
        body.append(f"{pad}else:  # {_py_text(features[f])} > {_short(t32)}")
        emit(node.right, depth + 1)

    emit(root, 1)
    where = f" for {_py_text(env_name)}" if env_name else ""
    lines = [
        f'"""A decision tree policy{where}, exported by gailjax ({arrays.n_leaves} leaves).',
        "",
        f"{function_name}(obs) -> int takes a sequence of {arrays.n_features} numbers:",
        *[f"  obs[{i}]: {_py_text(name)}" for i, name in enumerate(features)],
        "and returns an action:",
        *[f"  {a} = {_py_text(n)}" for a, n in enumerate(actions)],
        "",
        "It decides exactly as the tree scikit-learn fitted (which compares float32 values):",
        "each threshold below is the largest float64 whose float32 rounding is at most the",
        "tree's float32 threshold, so comparing the float64 input with it gives the float32",
        "comparison's answer for every input. Pure Python, no imports.",
        '"""',
        "",
        f"FEATURE_NAMES = {tuple(features)!r}",
        f"ACTION_NAMES = {tuple(actions)!r}",
        "",
        "",
        f"def {function_name}(obs) -> int:",
        f'    """The action for one observation of {arrays.n_features} numbers."""',
        f"    if len(obs) != {arrays.n_features}:",
        f'        raise ValueError(f"expected {arrays.n_features} numbers, got {{len(obs)}}")',
    ]
    for f in used:
        lines.append(f"    x{f} = float(obs[{f}])")
    if used:
        nan_test = " or ".join(f"x{f} != x{f}" for f in used)
        lines.append(f"    if {nan_test}:")
        lines.append('        raise ValueError("obs contains NaN: a decision tree has no answer")')
    lines += body
    return "\n".join(lines) + "\n"


def _used_features(node) -> set[int]:
    if isinstance(node, trees.LeafNode):
        return set()
    return {node.feature} | _used_features(node.left) | _used_features(node.right)


def _py_text(text) -> str:
    """A name as the Python module's docstring and comments show it: one line of printable
    characters, with ``?`` for a quote, a backslash or any character that is not printable
    (control, format, surrogate, separator), and one space for a run of whitespace. The exact
    names are the module's data, ``FEATURE_NAMES`` and ``ACTION_NAMES`` (repr-quoted)."""
    return " ".join(
        "".join(ch if ch.isprintable() and ch not in '"\\' else "?" for ch in word)
        for word in str(text).split()
    )


# --- C --------------------------------------------------------------------------------------


def c_float_literal(t32) -> str:
    """The exact C ``float`` literal of a float32 value, in hexadecimal (``%a``)."""
    t = np.float32(t32)
    if not np.isfinite(t):
        raise GailjaxError(f"threshold: {t} is not finite")
    text = float(t).hex()  # e.g. '0x1.99999a0000000p-4'
    mantissa, exponent = text.split("p")
    if "." in mantissa:
        mantissa = mantissa.rstrip("0").rstrip(".")
    return f"{mantissa}p{exponent}f"


def to_c(
    tree,
    feature_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    *,
    env_name: str | None = None,
    function_name: str = "policy",
) -> str:
    """A C99 source file defining ``int function_name(const float *obs)``; ``tree`` as for
    :func:`to_python`."""
    arrays, features, actions, root, env_name = _prepared(
        tree, feature_names, action_names, env_name, function_name, "c"
    )
    body: list[str] = []

    def emit(node, depth):
        pad = "    " * depth
        if isinstance(node, trees.LeafNode):
            body.append(f"{pad}return {node.action}; /* {_c_text(actions[node.action])} */")
            return
        f, t32 = node.feature, np.float32(node.threshold)
        body.append(
            f"{pad}if (obs[{f}] <= {c_float_literal(t32)}) {{ "
            f"/* {_c_text(features[f])} <= {_short(t32)} */"
        )
        emit(node.left, depth + 1)
        body.append(f"{pad}}} else {{")
        emit(node.right, depth + 1)
        body.append(f"{pad}}}")

    emit(root, 1)
    where = f" for {_c_text(env_name)}" if env_name else ""
    lines = [
        f"/* A decision tree policy{where}, exported by gailjax ({arrays.n_leaves} leaves).",
        " *",
        f" * int {function_name}(const float *obs) reads obs[0 .. {arrays.n_features - 1}]:",
        *[f" *   obs[{i}]: {_c_text(name)}" for i, name in enumerate(features)],
        " * and returns an action:",
        *[f" *   {a} = {_c_text(n)}" for a, n in enumerate(actions)],
        " *",
        " * It decides exactly as the tree scikit-learn fitted: the comparisons are in float",
        " * against exact hexadecimal float thresholds. A NaN feature goes to the right child.",
        " */",
        "",
        f"int {function_name}(const float *obs);",
        "",
        f"int {function_name}(const float *obs)",
        "{",
    ]
    if isinstance(root, trees.LeafNode):
        lines.append("    (void)obs;")
    lines += body
    lines.append("}")
    return "\n".join(lines) + "\n"


# printable ASCII less "*" and "\\" (no "*/" or "/*" can form, no line splice) and "?" (no
# trigraph): nothing in a comment made of these can end it or reach the code
_C_COMMENT_CHARS = frozenset(
    string.ascii_letters + string.digits + " !\"#$%&'()+,-./:;<=>@[]^_`{|}~"
)


def _c_text(text) -> str:
    """A name as the C file's comments show it: characters of a whitelist (printable ASCII
    but ``*``, ``\\`` and ``?``), ``_`` for any other, one space for a run of whitespace."""
    return " ".join(
        "".join(ch if ch in _C_COMMENT_CHARS else "_" for ch in word) for word in str(text).split()
    )


# --- JSON -------------------------------------------------------------------------------------


def to_json(
    tree,
    feature_names: Sequence[str] | None = None,
    action_names: Sequence[str] | None = None,
    *,
    env_name: str | None = None,
) -> dict:
    """The tree file (:func:`gailjax.trees.to_json`, the one format) of a classifier, with its
    names (checked against the tree; defaults where not given) and environment."""
    tree, feature_names, action_names, env_name = _of_result(
        tree, feature_names, action_names, env_name
    )
    features, actions = _names(_arrays(tree), feature_names, action_names)
    return trees.to_json(tree, features, actions, env_name=env_name)


def tree_arrays_from_json(data, source: str = "tree") -> trees.TreeArrays:
    """The :class:`~gailjax.trees.TreeArrays` of a tree file (:func:`gailjax.trees.read`: this
    format or an older one), bit for bit, checked, and checked against the environment or the
    action names it carries."""
    file = trees.read(data, source)
    _checked_for_env(file.arrays, file.env, file.feature_names, file.action_names, source)
    return file.arrays


def _checked_for_env(tree, env_name, feature_names, action_names, source: str, names_source=None):
    """``(feature names, action names)`` of a tree read from ``source`` (its names from
    ``names_source``, by default the same file), checked against what they say the tree is
    for: the names are lists of strings; the tree acts in the environment gailjax knows by
    ``env_name`` (its features and action space; its names are the default), or, where gailjax
    does not know the environment, in as many actions as the names count."""
    names_source = names_source or source
    if env_name is not None and not isinstance(env_name, str):
        raise GailjaxError(f"{names_source}: env must be a name (a string), got {env_name!r}")
    feature_names = _name_list(feature_names, f"{names_source}: feature_names")
    action_names = _name_list(action_names, f"{names_source}: action_names")
    n_features = tree.n_features if isinstance(tree, trees.TreeArrays) else tree.n_features_in_
    space = None
    if env_name in ALL_ENV_NAMES:
        from gailjax import envs

        spec = envs.make(env_name)
        space, where = spec.action_space, env_name
        if n_features != spec.obs_dim:
            raise GailjaxError(
                f"{source}: a tree on {n_features} features, but {env_name} has {spec.obs_dim}"
            )
        feature_names = list(spec.feature_names) if feature_names is None else feature_names
        action_names = list(spec.action_names) if action_names is None else action_names
        try:
            space.check_width(len(action_names), env_name)
        except GailjaxError as err:
            raise GailjaxError(f"{names_source}: {err}") from None
    elif action_names is not None:
        if not action_names:
            raise GailjaxError(f"{names_source}: action_names is empty; a tree needs an action")
        space = spaces.Discrete(len(action_names), tuple(action_names))
        where = f"{names_source}'s action_names"
    elif isinstance(tree, (trees.TreeArrays, trees.DecisionTreeClassifier)):
        space, where = spaces.INDEX, _ANY_ACTIONS  # nothing says how many: an index >= 0
    if feature_names is not None and len(feature_names) != n_features:
        raise GailjaxError(
            f"{names_source}: {len(feature_names)} feature_names for a tree on {n_features} "
            "features"
        )
    if space is not None:
        if isinstance(tree, trees.TreeArrays):
            space.check_tree_arrays(tree, where, source)
        else:
            space.check_tree(tree, where, source)
    return feature_names, action_names


# --- reading an extract's folder ------------------------------------------------------------


def read_results_tree(path: str | Path):
    """``(tree, env name, feature names, action names)`` from an extract's folder (its
    tree.json and results.json), a tree.json, or a file :func:`to_json` wrote."""
    path = Path(path)
    if path.is_dir():
        results_path, tree_path = path / "results.json", path / "tree.json"
        if not tree_path.exists():
            raise GailjaxFileNotFoundError(
                f"RESULTS_DIR: {tree_path} not found; point at an output folder of `gailjax "
                "extract` (an older extract without tree.json: run it again)"
            )
    elif path.is_file():
        results_path, tree_path = path.parent / "results.json", path
    else:
        raise GailjaxFileNotFoundError(f"RESULTS_DIR: no such folder or file {path}")
    file = trees.read(read_json(tree_path, "RESULTS_DIR"), source=str(tree_path))
    tree = file.arrays if file.estimator is None else file.estimator
    env_name, feature_names, action_names = file.env, file.feature_names, file.action_names
    names_source = str(tree_path)  # an exported file says what it is for
    if (env_name, feature_names, action_names) == (None, None, None):  # an extract's tree.json
        names_source = str(results_path)
        if results_path.exists():
            results = read_json(results_path, "RESULTS_DIR")
            if isinstance(results, dict):
                env_name = results.get("env")
                feature_names = results.get("feature_names")
                action_names = results.get("action_names")
    feature_names, action_names = _checked_for_env(
        tree, env_name, feature_names, action_names, str(tree_path), names_source
    )
    return tree, env_name, feature_names, action_names


# --- back in gymnasium ----------------------------------------------------------------------


class TreePolicy:
    """``policy(obs) -> int`` for a plain gymnasium loop: the observation cast to float32 and
    given to :func:`gailjax.trees.predict` (the one walk, exactly scikit-learn's answer)."""

    def __init__(self, arrays: trees.TreeArrays, feature_names=None, action_names=None):
        self.arrays = arrays
        self.n_features = arrays.n_features
        self.feature_names = None if feature_names is None else tuple(feature_names)
        self.action_names = None if action_names is None else tuple(action_names)

    def __call__(self, obs) -> int:
        with np.errstate(over="ignore"):
            x = np.asarray(obs, dtype=np.float64).astype(np.float32)
        if x.shape != (self.n_features,):
            raise ValueError(f"obs: expected shape ({self.n_features},), got {x.shape}")
        if np.isnan(x).any():
            raise ValueError("obs contains NaN; a decision tree has no answer for it")
        return int(trees.predict(self.arrays, x))


def to_gymnasium_policy(tree_or_results_dir) -> TreePolicy:
    """A callable ``policy(obs) -> int`` to drop into a gymnasium loop::

        policy = gailjax.to_gymnasium_policy("runs/CartPole-v1-dagger-depth3-seed0")
        obs, _ = env.reset(seed=0)
        while True:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            ...

    ``tree_or_results_dir``: a TreeArrays, a fitted DecisionTreeClassifier, a
    :class:`~gailjax.job.Result` of :func:`gailjax.extract` (with its environment's names), an
    extract's output folder, its tree.json, or a JSON file written by
    ``gailjax export --format json``.
    """
    if isinstance(tree_or_results_dir, (str, Path)):
        tree, _, feature_names, action_names = read_results_tree(tree_or_results_dir)
        return TreePolicy(_arrays(tree), feature_names, action_names)
    tree, feature_names, action_names, _ = _of_result(tree_or_results_dir)
    return TreePolicy(_arrays(tree), feature_names, action_names)
