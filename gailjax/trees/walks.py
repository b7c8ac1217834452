"""Which form of THE walk a compiled tree takes, chosen by measuring them on this machine.

The walk (:func:`gailjax.trees.predict.leaf_index`) has three forms that reach the same leaf
for every state: the *gather* form reads ``obs[feature[node]]`` and ``threshold[node]`` at each
step; the *select* form picks the feature and the step with ``where`` over all splits and
columns; the *path* form picks, at each level, the reached split's feature index and threshold
with ``where`` on the go-right bits so far, then one column. The select and path forms look the
leaf's action up with ``where`` on the leaf's bits too
(:func:`gailjax.trees.predict.leaf_action_form`), so under ``vmap`` they are element-wise and
XLA fuses each into one loop. Which is fastest depends on the CPU and the shape (on a 2-core AMD
EPYC with AVX2 the gathers won at every shape while the select form read the leaf's action by a
gather; since it selects that too, select and path win at depth 3 by about 4x, and path beats
select by 2x and more from depth 5; on a machine of an earlier session the selection won for
small trees), so none is hard-coded:

- a tree whose (splits x columns) exceed :data:`SELECT_WALK_LIMIT` always gathers (the select
  form's program grows with that product, and so does its compile time);
- otherwise the first tree of a shape class (depth, columns) in a process times the forms on
  :data:`PROBE_ROWS` random states (a fraction of a second each, compilation included) and keeps
  the fastest; the choice is remembered for the process and, when the compilation cache is on
  (:mod:`gailjax.cache`, as the CLI has it), in ``walks.json`` beside it, keyed by the CPU,
  the JAX version (the cache's folder is already one per JAX version) and the forms'
  :data:`VERSION`;
- ``GAILJAX_TREE_WALK=select``, ``=gather`` or ``=path`` forces a form (for benchmarks and
  tests), and ``=measure`` is the default.

The measurement runs in a thread of its own, so it executes even when the walk is being traced
inside another ``jit`` (JAX's trace state is per thread).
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
# (splits x columns) above which only the gather form is considered
SELECT_WALK_LIMIT = 192
PROBE_ROWS = 1 << 16
PROBE_REPEATS = 5
FILE = "walks.json"
# the forms' generation: part of a stored choice's key, so a choice measured on forms since
# changed is measured again (2: the select form looks its leaf's action up by selection too,
# and the path form)
VERSION = 2

_chosen: dict[tuple[int, int], str] = {}
_lock = threading.Lock()


def forced() -> str | None:
    """The form ``GAILJAX_TREE_WALK`` forces, or None (measure); an unknown value is an error."""
    value = os.environ.get(ENV, "measure").strip().lower()
    if value in ("", "measure"):
        return None
    if value not in FORMS:
        from gailjax.errors import GailjaxError

        raise GailjaxError(f"{ENV}={value!r}: expected {', '.join(FORMS)} or measure")
    return value


def form(depth: int, n_columns: int) -> str:
    """The walk a depth-``depth`` tree on ``n_columns`` columns takes on this machine."""
    n_splits = 2**depth - 1
    if depth == 0 or n_splits * n_columns > SELECT_WALK_LIMIT:
        return "gather"
    choice = forced()
    if choice is not None:
        return choice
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
    for name in FORMS:
        # as predict uses it: the walk, then the leaf's action, both in the form
        fns[name] = jax.jit(
            jax.vmap(
                lambda t, o, n=name: leaf_action_form(n, t, walk_form(n, t, o)), in_axes=(None, 0)
            )
        )
        leaves.append(np.asarray(jax.block_until_ready(fns[name](tree, states))))  # compiles
    seconds = dict.fromkeys(FORMS, float("inf"))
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
    choice = min(FORMS, key=lambda f: (seconds[f], f != "gather"))
    _store(key, choice, {f"{f}_seconds": seconds[f] for f in FORMS})
    return choice


def choices() -> dict[tuple[int, int], str]:
    """The choices this process made (shape class -> form)."""
    with _lock:
        return dict(_chosen)


def forget() -> None:
    """Forget this process's choices (the next tree of each class measures or reads again)."""
    with _lock:
        _chosen.clear()
