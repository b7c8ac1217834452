"""Which form of THE walk a compiled tree takes: a rule that holds on both CPUs measured.

The walk (:func:`gailjax.trees.predict.leaf_index`) has three forms that reach the same leaf
for every state: the *gather* form reads ``obs[feature[node]]`` and ``threshold[node]`` at each
step; the *select* form picks the feature and the step with ``where`` over all splits and
columns; the *path* form picks, at each level, the reached split's feature index and threshold
with ``where`` on the go-right bits so far, then one column. The select and path forms look the
leaf's action up with ``where`` on the leaf's bits too
(:func:`gailjax.trees.predict.leaf_action_form`), so under ``vmap`` they are element-wise and
XLA fuses each into one loop.

Measured on two CPUs, a 2-core AMD EPYC with AVX2 and no AVX-512 and a 2-core AMD EPYC (Zen 5)
with AVX-512 (``python benchmarks/tree_predict.py --repeats 25``, benchmarks/README), the path
form is the fastest at every shape timed, up to depth 8: 2-5.5x faster than the gathers on
2**20 states. Its compile time is the gathers' up to depth 6 (0.33 s against 0.25 s at depth 6
on 8 columns) and grows about twice per level beyond (1.1 s against 0.3 s at depth 8). Hence
THE RULE, the default: the path form up to :data:`PATH_DEPTH_LIMIT`, the gathers deeper (and
for a tree of no split). A rule rather than a measurement at first use also keeps the form,
and with it the float rounding of a continuous environment's rollout that XLA fuses with the
walk, the same in every process on a machine, whatever the machine was doing when it would
have measured.

``GAILJAX_TREE_WALK`` overrides it: ``=select``, ``=gather`` or ``=path`` forces a form where the
form is allowed (the select form up to :data:`SELECT_WALK_LIMIT` (splits x columns), the path
form up to :data:`PATH_DEPTH_LIMIT`; the gathers elsewhere), and ``=measure`` times the allowed
forms on :data:`PROBE_ROWS` random states at the first tree of each shape class (depth,
columns) in a process and keeps the fastest, remembered in ``walks.json`` beside the
compilation cache (:mod:`gailjax.cache`) when it is on, keyed by the CPU, the JAX version and
the forms' :data:`VERSION`. The measurement runs in a thread of its own, so it executes even
when the walk is being traced inside another ``jit`` (JAX's trace state is per thread).
"""

from __future__ import annotations

import json
import os
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np

ENV = "GAILJAX_TREE_WALK"
FORMS = ("select", "gather", "path")
# (splits x columns) above which the select form is not used (its program grows with that)
SELECT_WALK_LIMIT = 192
# depth above which the path form is not used (its compile time about doubles per level)
PATH_DEPTH_LIMIT = 6
PROBE_ROWS = 1 << 16
PROBE_REPEATS = 5
FILE = "walks.json"
# the forms' generation: part of a stored choice's key, so a choice measured on forms since
# changed is measured again (2: the select form looks its leaf's action up by selection too,
# and the path form; 3: the forms measured are the ones the shape allows, the path form
# beyond SELECT_WALK_LIMIT included)
VERSION = 3

_chosen: dict[tuple[int, int], str] = {}
_lock = threading.Lock()


def mode() -> str:
    """What ``GAILJAX_TREE_WALK`` asks for: ``"rule"`` (the default), ``"measure"`` or a form
    to force; an unknown value is an error."""
    value = os.environ.get(ENV, "rule").strip().lower()
    if value in ("", "rule"):
        return "rule"
    if value not in (*FORMS, "measure"):
        from gailjax.errors import GailjaxError

        raise GailjaxError(f"{ENV}={value!r}: expected {', '.join(FORMS)}, rule or measure")
    return value


def allowed(depth: int, n_columns: int) -> tuple[str, ...]:
    """The forms a depth-``depth`` tree on ``n_columns`` columns may take (the gathers always)."""
    if depth == 0:
        return ("gather",)
    out = ["gather"]
    if depth <= PATH_DEPTH_LIMIT:
        out.append("path")
    if (2**depth - 1) * n_columns <= SELECT_WALK_LIMIT:
        out.append("select")
    return tuple(f for f in FORMS if f in out)


def rule(depth: int, n_columns: int) -> str:
    """The rule's form: the path up to :data:`PATH_DEPTH_LIMIT`, the gathers deeper."""
    return "path" if "path" in allowed(depth, n_columns) else "gather"


def form(depth: int, n_columns: int) -> str:
    """The walk a depth-``depth`` tree on ``n_columns`` columns takes."""
    forms = allowed(depth, n_columns)
    asked = mode()
    if asked in FORMS:
        return asked if asked in forms else "gather"
    if asked == "rule" or len(forms) == 1:
        return rule(depth, n_columns)
    key = (depth, n_columns)
    with _lock:
        if key not in _chosen:
            _chosen[key] = _stored(key) or _measured(key)
        return _chosen[key]


def machine_key() -> str:
    """The CPU (model and vector extensions) a choice was measured on, with the JAX version
    and the forms' :data:`VERSION`."""
    from gailjax.provenance import cpu_flags, cpu_model

    return f"{cpu_model()} [{' '.join(cpu_flags())}] jax {jax.__version__} walks {VERSION}"


def _file():
    from gailjax import cache

    folder = cache.folder()
    return None if folder is None else folder / FILE


def _read(path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _stored(key) -> str | None:
    path = _file()
    if path is None:
        return None
    entry = _read(path).get(machine_key(), {}).get(f"{key[0]}x{key[1]}")
    return entry.get("form") if isinstance(entry, dict) and entry.get("form") in FORMS else None


def _store(key, choice: str, seconds: dict) -> None:
    path = _file()
    if path is None:
        return
    data = _read(path)
    data.setdefault(machine_key(), {})[f"{key[0]}x{key[1]}"] = {"form": choice, **seconds}
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True))
        os.replace(tmp, path)
    except OSError:  # a read-only cache folder: the choice stays for this process
        tmp.unlink(missing_ok=True)


def probe_tree(depth: int, n_columns: int, seed: int = 0):
    """A random complete tree of the shape class, as :class:`TreeArrays` (the probe's)."""
    from gailjax.trees.arrays import TreeArrays

    rng = np.random.default_rng(seed)
    n_splits = 2**depth - 1
    return TreeArrays(
        feature=jnp.asarray(rng.integers(0, n_columns, n_splits), jnp.int32),
        threshold=jnp.asarray(rng.normal(size=n_splits), jnp.float32),
        is_split=jnp.ones(n_splits, bool),
        leaf_action=jnp.arange(2**depth, dtype=jnp.int32),
        n_features=n_columns,
    )


def time_forms(depth: int, n_columns: int, rows: int = PROBE_ROWS, repeats: int = PROBE_REPEATS):
    """Seconds per call of each form on ``rows`` random states (the best of ``repeats``), and
    whether they all reached the same leaves."""
    from gailjax.trees.predict import leaf_action_form, walk_form

    tree = probe_tree(depth, n_columns)
    states = jnp.asarray(np.random.default_rng(1).normal(size=(rows, n_columns)), jnp.float32)
    fns, leaves = {}, []
    for name in allowed(depth, n_columns):
        # as predict uses it: the walk, then the leaf's action, both in the form
        fns[name] = jax.jit(
            jax.vmap(
                lambda t, o, n=name: leaf_action_form(n, t, walk_form(n, t, o)), in_axes=(None, 0)
            )
        )
        leaves.append(np.asarray(jax.block_until_ready(fns[name](tree, states))))  # compiles
    seconds = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):  # the forms in turn, so a busy moment of the machine hits all
        for name, fn in fns.items():
            start = time.perf_counter()
            jax.block_until_ready(fn(tree, states))
            seconds[name] = min(seconds[name], time.perf_counter() - start)
    return seconds, all(np.array_equal(leaves[0], other) for other in leaves[1:])


def _measured(key) -> str:
    out: dict = {}

    def run():  # a thread of its own: executes even while another jit is tracing
        try:
            out["seconds"], out["same"] = time_forms(*key)
        except Exception as err:  # noqa: BLE001 - a failed probe falls back, said below
            out["error"] = err

    thread = threading.Thread(target=run, name="gailjax-walk-probe")
    thread.start()
    thread.join()
    if "error" in out or not out.get("same"):
        return "gather"  # the form that works on every tree size
    seconds = out["seconds"]
    choice = min(seconds, key=lambda f: (seconds[f], f != "gather"))
    _store(key, choice, {f"{f}_seconds": seconds[f] for f in seconds})
    return choice


def choices() -> dict[tuple[int, int], str]:
    """The choices this process made (shape class -> form)."""
    with _lock:
        return dict(_chosen)


def forget() -> None:
    """Forget this process's choices (the next tree of each class measures or reads again)."""
    with _lock:
        _chosen.clear()
