"""Batch prediction: gailjax's compiled tree vs scikit-learn's ``DecisionTreeClassifier.predict``.

A depth-``--depth`` tree is fitted on 4-feature data (CartPole-like states labelled by the
closed-form CartPole controller, or Gaussian states with random labels), then ``--n`` float32
states (default 1M) are classified three ways:

(a) ``sklearn_tree.predict(states)`` on the float32 numpy array;
(b) ``gailjax.trees.predict(tree_arrays, states)``: the checked public API, including its NaN
    check (in the walk's own pass) and the host->device copy, returning a numpy array;
(b64) the same on a copy of the states at a 64-byte aligned address, which the CPU backend
    uses without a host->device copy (numpy's large arrays usually sit 16 bytes past a page);
(c) ``gailjax.trees._predict_batch_jit(tree_arrays, device_states)`` on a device-resident jax
    array (the path used inside fidelity computations), with ``block_until_ready``.

All three must give identical actions (checked before timing; the script exits with status 1 if
they differ). Each timing is the median of ``--repeats`` calls after one warm-up call, the
methods timed in turn (a, b, b64, c, a, b, ...), so a busy moment of a shared machine hits all
of them alike. This is a measurement script: the speed-ups are printed and recorded, not
asserted.

    python benchmarks/tree_predict.py              # defaults (1M states)
    python benchmarks/tree_predict.py --n 100000   # quick
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import record  # benchmarks/record.py: results as data

from gailjax import trees
from gailjax.provenance import machine_info

PREDICT = importlib.import_module("gailjax.trees.predict")  # walk_form: both forms
WALKS = importlib.import_module("gailjax.trees.walks")  # the form chosen on this machine
WALK_NAMES = {"select": "selection walk", "gather": "gather walk", "path": "path walk"}
SCRIPT_NAME = Path(__file__).stem
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / f"{SCRIPT_NAME}.json"
N_FEATURES = 4
# Roughly the region CartPole-v1 visits before termination: x, x_dot, theta, theta_dot.
CARTPOLE_HIGH = np.array([2.4, 3.0, 0.21, 3.5], dtype=np.float32)


def aligned_copy(a: np.ndarray, align: int = 64) -> np.ndarray:
    """A C-contiguous copy of ``a`` whose data starts at a multiple of ``align`` bytes."""
    raw = np.empty(a.nbytes + align, np.uint8)
    start = (-raw.ctypes.data) % align
    out = raw[start : start + a.nbytes].view(a.dtype).reshape(a.shape)
    out[...] = a
    return out


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=(
            "Time gailjax's compiled decision-tree prediction (checked public API and the "
            "jitted device path) against sklearn DecisionTreeClassifier.predict on the same "
            "float32 states, after checking the outputs are identical."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--n", type=int, default=1_000_000, help="number of states to classify")
    p.add_argument("--depth", type=int, default=3, help="decision-tree max_depth")
    p.add_argument(
        "--data",
        choices=("cartpole", "random"),
        default="cartpole",
        help="cartpole: uniform states in CartPole's range labelled by the closed-form "
        "controller; random: standard-normal states with random binary labels",
    )
    p.add_argument("--fit-n", type=int, default=20_000, help="number of states the tree is fit on")
    p.add_argument(
        "--ccp-alpha",
        type=float,
        default=0.0,
        help="cost-complexity pruning (0 keeps the tree at full depth)",
    )
    p.add_argument("--repeats", type=int, default=15, help="timed calls per method (median)")
    p.add_argument("--seed", type=int, default=0, help="seed for the data and the tree")
    p.add_argument(
        "--target",
        type=float,
        default=5.0,
        help="speed-up over sklearn that is reported as the target of the public API (numpy)",
    )
    p.add_argument(
        "--device-target",
        type=float,
        default=10.0,
        help="speed-up over sklearn that is reported as the target of the device path",
    )
    p.add_argument(
        "--walks",
        default="3x4,3x6,5x6,6x8,7x4,8x2",
        help="DEPTHxFEATURES trees on which the forms of the walk (selection, gathers, path) are "
        "timed on 2**20 device-resident states, each with its compile time; '' skips them",
    )
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="where to write the JSON results")
    args = p.parse_args(argv)
    for name in ("n", "fit_n", "repeats"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    return args


def make_data(kind: str, n: int, rng: np.random.Generator):
    """``n`` float32 states with 4 features and integer labels."""
    if kind == "cartpole":
        states = rng.uniform(-CARTPOLE_HIGH, CARTPOLE_HIGH, size=(n, N_FEATURES))
        states = states.astype(np.float32)
        x, x_dot, theta, theta_dot = states.T
        labels = (theta + 0.5 * theta_dot + 0.01 * x + 0.1 * x_dot > 0).astype(np.int32)
    else:
        states = rng.standard_normal((n, N_FEATURES), dtype=np.float32)
        labels = rng.integers(0, 2, size=n, dtype=np.int32)
    return states, labels


def time_calls(fn, repeats: int) -> dict:
    """One warm-up call, then ``repeats`` timed calls."""
    return time_in_turn({"": fn}, repeats)[""]


def time_in_turn(fns: dict, repeats: int) -> dict:
    """One warm-up call of each, then ``repeats`` rounds of one timed call of each in turn."""
    warmup, seconds = {}, {name: [] for name in fns}
    for name, fn in fns.items():
        t0 = time.perf_counter()
        fn()
        warmup[name] = time.perf_counter() - t0
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            seconds[name].append(time.perf_counter() - t0)
    return {
        name: {
            "warmup_seconds": warmup[name],
            "seconds": seconds[name],
            "median_seconds": statistics.median(seconds[name]),
            "min_seconds": min(seconds[name]),
        }
        for name in fns
    }


def main(argv=None) -> int:
    args = parse_args(argv)
    info = machine_info()
    rng = np.random.default_rng(args.seed)
    print(
        f"{SCRIPT_NAME}: n={args.n:,} float32 states x {N_FEATURES} features, "
        f"depth-{args.depth} tree on {args.data} data, backend={info['jax_backend']}, "
        f"{info['cpu_count']} CPUs",
        flush=True,
    )

    fit_states, fit_labels = make_data(args.data, args.fit_n, rng)
    sk_tree = trees.fit(
        fit_states,
        fit_labels,
        max_depth=args.depth,
        ccp_alpha=args.ccp_alpha,
        random_state=args.seed,
    )
    tree_arrays = trees.compile_tree(sk_tree)
    states, _ = make_data(args.data, args.n, rng)
    assert states.dtype == np.float32 and states.flags.c_contiguous
    states_64 = aligned_copy(states)
    device_states = jax.device_put(jnp.asarray(states))
    jax.block_until_ready(device_states)
    print(
        f"tree: depth {sk_tree.get_depth()}, {sk_tree.get_n_leaves()} leaves "
        f"(compiled for depth {tree_arrays.max_depth})",
        flush=True,
    )

    # --- identical outputs (checked before any timing) ---
    out_sklearn = np.asarray(sk_tree.predict(states))
    out_public = trees.predict(tree_arrays, states)
    out_public_64 = trees.predict(tree_arrays, states_64)
    out_device = np.asarray(
        jax.block_until_ready(trees._predict_batch_jit(tree_arrays, device_states))
    )
    mismatch_public = int((out_public != out_sklearn).sum() + (out_public_64 != out_sklearn).sum())
    mismatch_device = int((out_device != out_sklearn).sum())
    identical = mismatch_public == 0 and mismatch_device == 0
    action_counts = {
        int(a): int(c) for a, c in zip(*np.unique(out_sklearn, return_counts=True), strict=True)
    }
    print(
        f"identical outputs: {identical} (mismatches: public API {mismatch_public}, "
        f"device path {mismatch_device}; action counts {action_counts})",
        flush=True,
    )

    # --- timings ---
    print("timing ...", flush=True)
    timed = time_in_turn(
        {
            "sklearn": lambda: sk_tree.predict(states),
            "public": lambda: trees.predict(tree_arrays, states),
            "public_64": lambda: trees.predict(tree_arrays, states_64),
            "device": lambda: jax.block_until_ready(
                trees._predict_batch_jit(tree_arrays, device_states)
            ),
        },
        args.repeats,
    )
    t_sklearn, t_public, t_public_64, t_device = (
        timed[k] for k in ("sklearn", "public", "public_64", "device")
    )

    speedup_public = t_sklearn["median_seconds"] / t_public["median_seconds"]
    speedup_public_64 = t_sklearn["median_seconds"] / t_public_64["median_seconds"]
    speedup_device = t_sklearn["median_seconds"] / t_device["median_seconds"]
    rows = [
        ("(a) sklearn DecisionTreeClassifier.predict", t_sklearn, None),
        ("(b) gailjax.trees.predict (checked, numpy in/out)", t_public, speedup_public),
        ("(b64) the same, 64-byte aligned numpy states", t_public_64, speedup_public_64),
        ("(c) trees._predict_batch_jit (device array)", t_device, speedup_device),
    ]
    print()
    print(f"{'method':<52} {'median ms':>10} {'min ms':>9} {'M states/s':>11} {'vs (a)':>8}")
    print("-" * 94)
    for name, t, speedup in rows:
        rate = args.n / t["median_seconds"] / 1e6
        sp = f"{speedup:>7.1f}x" if speedup is not None else f"{'1.0x':>8}"
        print(
            f"{name:<52} {1e3 * t['median_seconds']:>10.2f} {1e3 * t['min_seconds']:>9.2f} "
            f"{rate:>11.1f} {sp}"
        )
    print("-" * 94)
    for label, sp, target in (
        ("(b) public API", speedup_public, args.target),
        ("(b64) public API, aligned", speedup_public_64, args.target),
        ("(c) device path", speedup_device, args.device_target),
    ):
        met = "MET" if sp >= target else "NOT MET"
        print(f"speed-up {label} over sklearn: {sp:.1f}x  (target >= {target:g}x: {met})")

    walks = compare_walks(args.walks, args.repeats, args.seed)

    payload = {
        "walks": walks,
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "tree": {
            "depth": int(sk_tree.get_depth()),
            "n_leaves": int(sk_tree.get_n_leaves()),
            "compiled_depth": tree_arrays.max_depth,
            "rules": trees.rules(tree_arrays),
        },
        "identical_outputs": identical,
        "mismatches": {"public_api": mismatch_public, "device_path": mismatch_device},
        "action_counts": action_counts,
        "sklearn_predict": t_sklearn,
        "gailjax_predict_public": t_public,
        "gailjax_predict_public_aligned_64": t_public_64,
        "gailjax_predict_batch_jit_device": t_device,
        "speedup_public_aligned_64_vs_sklearn": speedup_public_64,
        "speedup_public_vs_sklearn": speedup_public,
        "speedup_device_vs_sklearn": speedup_device,
        "target_speedup": args.target,
        "target_speedup_device": args.device_target,
        "target_met_public": speedup_public >= args.target,
        "target_met_device": speedup_device >= args.device_target,
    }
    tables = [
        record.table(
            f"Predicting {args.n:,} float32 states ({args.data} data, a depth-"
            f"{sk_tree.get_depth()} tree of {sk_tree.get_n_leaves()} leaves; outputs identical: "
            f"{identical})",
            ["method", "median ms", "M states/s", "vs sklearn"],
            [
                [
                    name,
                    f"{1e3 * t['median_seconds']:.2f}",
                    f"{args.n / t['median_seconds'] / 1e6:.1f}",
                    f"{speedup if speedup is not None else 1.0:.1f}x",
                ]
                for name, t, speedup in rows
            ],
            note=f"Targets: >= {args.target:g}x sklearn for the public API (numpy in and out), "
            f">= {args.device_target:g}x for the device path.",
        )
    ]
    shapes = [w for w in walks if "depth" in w]
    if shapes:
        tables.append(
            record.table(
                "The forms of the walk on 2**20 device-resident states (same leaves in every row)",
                ["tree"]
                + [f"{WALK_NAMES[f]} ms" for f in WALKS.FORMS]
                + ["fastest", "compile s (select / gather / path)", "chosen", "same leaves"],
                [
                    [f"depth {w['depth']} x {w['n_features']} features"]
                    + [f"{1e3 * w[f'{f}_median_seconds']:.1f}" for f in WALKS.FORMS]
                    + [
                        min(WALKS.FORMS, key=lambda f, w=w: w[f"{f}_median_seconds"]),
                        " / ".join(f"{w[f'{f}_compile_seconds']:.2f}" for f in WALKS.FORMS),
                        w["chosen"],
                        str(w["identical"]),
                    ]
                    for w in shapes
                ],
                note="chosen: the form predict takes (gailjax.trees.walks' rule: the path form "
                f"up to depth {WALKS.PATH_DEPTH_LIMIT}, the gathers deeper).",
            )
        )
    record.save(args.out, SCRIPT_NAME, payload, tables, argv)
    if not identical:
        print("ERROR: gailjax and sklearn predictions differ", file=sys.stderr)
        return 1
    return 0


def compare_walks(spec: str, repeats: int, seed: int) -> list[dict]:
    """Every form of ``trees.leaf_index`` (with its lookup of the leaf's action) on random
    trees, fresh ``jit`` each (the limit is read at trace time), timed in turn, and one tree's
    walk on 2**20 rows against 2**20 - 3 rows."""
    rows, first = [], None
    rng = np.random.default_rng(seed)
    if spec:
        print(f"\nthe forms of the walk ({', '.join(WALKS.FORMS)}), 2**20 device-resident states:")
    for item in filter(None, spec.split(",")):
        depth, n_features = (int(v) for v in item.split("x"))
        X = rng.normal(size=(5000, n_features)).astype(np.float32)
        tree = trees.compile_tree(
            trees.fit(X, rng.integers(0, 3, 5000), max_depth=depth, ccp_alpha=0.0)
        )
        states = jax.device_put(rng.normal(size=(1 << 20, n_features)).astype(np.float32))
        row = {"depth": depth, "n_features": n_features}
        outputs, compiled = [], {}
        for form in WALKS.FORMS:
            fn = jax.jit(
                jax.vmap(
                    lambda t, o, f=form: PREDICT.leaf_action_form(f, t, PREDICT.walk_form(f, t, o)),
                    in_axes=(None, 0),
                )
            )
            start = time.perf_counter()
            compiled[form] = fn.lower(tree, states).compile()
            row[f"{form}_compile_seconds"] = time.perf_counter() - start
            outputs.append(np.asarray(compiled[form](tree, states)))
        seconds = {form: [] for form in WALKS.FORMS}
        for _ in range(repeats):  # in turn, so a busy moment of a shared machine hits every form
            for form, c in compiled.items():
                start = time.perf_counter()
                jax.block_until_ready(c(tree, states))
                seconds[form].append(time.perf_counter() - start)
        for form in WALKS.FORMS:
            row[f"{form}_median_seconds"] = statistics.median(seconds[form])
        row["chosen"] = WALKS.form(depth, n_features)  # what predict takes
        row["identical"] = all(np.array_equal(outputs[0], o) for o in outputs[1:])
        rows.append(row)
        first = first or (tree, states)
        print(
            f"  depth {depth} x {n_features} features: "
            + ", ".join(
                f"{form} {1e3 * row[f'{form}_median_seconds']:.1f} ms "
                f"(compile {row[f'{form}_compile_seconds']:.2f} s)"
                for form in WALKS.FORMS
            )
            + f"; chosen {row['chosen']}, same leaves: {row['identical']}"
        )
    if first:  # the row count: an odd one walks as an even one and one row apart
        tree, states = first
        jitted = trees._predict_batch_jit
        for name, batch in (("2**20 rows", states), ("2**20 - 3 rows", states[: (1 << 20) - 3])):
            t = time_calls(lambda a=tree, b=batch: jax.block_until_ready(jitted(a, b)), repeats)
            rows.append({"row_count": name, "median_seconds": t["median_seconds"]})
            print(f"  the first tree on {name}: {1e3 * t['median_seconds']:.1f} ms")
    return rows


if __name__ == "__main__":
    sys.exit(main())
