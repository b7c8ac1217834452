"""Fixed-seed extractions of every extractor to JSON, and a field-by-field comparison of two such
files: to check that a change to the house leaves every result identical.

Cases (small budgets, seed 0): BC, GAIL with all four options, DAgger, VIPER and AggreVaTe on
CartPole-v1, MountainCar-v0 and Acrobot-v1; BC, DAgger, VIPER and GAIL on Pendulum-v1; an
oblique BC tree and a refined tree on CartPole-v1; one small sweep task. Each case records the
tree (``trees.tree_to_json``), its rules, the results record (``Result.to_dict``: the
evaluation, the config) and the history, with the compilation cache off.

    PYTHONPATH=/path/to/old/checkout python benchmarks/fixed_seed_outputs.py --out before.json
    python benchmarks/fixed_seed_outputs.py --out after.json --compare before.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

DISCRETE = ("CartPole-v1", "MountainCar-v0", "Acrobot-v1")
SMALL = {
    "bc": {},
    "gail": dict(
        epochs=3,
        disc_steps=50,
        own_generator_trajectories=True,
        access_to_expert=True,
        sample_with_cost=True,
        discriminate_with_cost=True,
    ),
    "dagger": dict(iterations=3, selection_episodes=5),
    "viper": dict(iterations=3, selection_episodes=5),
    "aggrevate": dict(iterations=2, selection_episodes=5),
}
CONTINUOUS = {"bc": {}, "dagger": SMALL["dagger"], "viper": SMALL["viper"], "gail": SMALL["gail"]}


def _plain(x):
    """JSON-able, with floats kept exactly (repr round-trips)."""
    import numpy as np

    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (np.floating, float)):
        return repr(float(x))
    if isinstance(x, np.integer):
        return int(x)
    return x


def _case(result) -> dict:
    from gailjax import trees

    record = result.to_dict()
    record.pop("seconds", None)
    record.pop("timing", None)
    return {
        "tree": trees.tree_to_json(result.extraction.tree),
        "rules": result.rules,
        "result": record,
        "history": list(result.extraction.history),
    }


def run() -> dict:
    import gailjax as gj

    out = {}
    oblique = gj.extract(
        "CartPole-v1", "zoo", algorithm="bc", seed=0, n_eval_episodes=10, split="oblique", depth=2
    )
    out["CartPole-v1 bc oblique"] = _case(oblique)
    refined = gj.refine(
        "CartPole-v1",
        out_bc := gj.extract("CartPole-v1", "zoo", algorithm="bc", depth=2, seed=0).extraction,
        seed=0,
        n_eval_episodes=10,
        n_test_episodes=10,
        generations=2,
    )
    del out_bc
    from gailjax import trees

    out["CartPole-v1 refined"] = {
        "tree": trees.tree_to_json(refined.tree),
        "after": refined.after.to_dict(),
        "before": refined.before.to_dict(),
        "selected": refined.selected,
        "history": list(refined.history),
        "config": refined.config,
    }
    out["sweep task"] = _sweep_rows()
    for env in DISCRETE:
        for algo, settings in SMALL.items():
            r = gj.extract(env, "zoo", algorithm=algo, seed=0, n_eval_episodes=10, **settings)
            out[f"{env} {algo}"] = _case(r)
            print(f"{env} {algo}: {r.evaluated.record.reward.mean:.2f}", file=sys.stderr)
    for algo, settings in CONTINUOUS.items():
        r = gj.extract(
            "Pendulum-v1", "zoo", algorithm=algo, seed=0, n_eval_episodes=10, ccp_alpha=0.0,
            **settings,
        )  # fmt: skip
        out[f"Pendulum-v1 {algo}"] = _case(r)
        print(f"Pendulum-v1 {algo}: {r.evaluated.record.reward.mean:.2f}", file=sys.stderr)
    return _plain(out)


def _sweep_rows():
    """The smoke preset's tasks (GAIL groups, BC and DAgger), each run as a sweep worker does."""
    from gailjax.sweep import tasks as runner
    from gailjax.sweep.config import preset

    grid_runs, settings = preset("smoke")
    rows = []
    for task in runner.plan(
        grid_runs, n_eval_episodes=settings["n_eval_episodes"], **settings["gail"]
    ):
        for row in runner.run_task(task):
            rows.append({k: v for k, v in row.items() if k not in ("seconds", "timing", "time")})
    return rows


def compare(a, b, path="") -> list[str]:
    """Every field where ``a`` and ``b`` differ, by its path."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [f"{path}/{k}: only in one" for k in sorted(set(a) ^ set(b))]
        for k in sorted(set(a) & set(b)):
            out += compare(a[k], b[k], f"{path}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: lengths {len(a)} and {len(b)}"]
        return [
            d
            for i, (x, y) in enumerate(zip(a, b, strict=True))
            for d in compare(x, y, f"{path}[{i}]")
        ]
    return [] if a == b else [f"{path}: {str(a)[:80]} != {str(b)[:80]}"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--compare", type=Path, help="an earlier --out file to compare with")
    args = parser.parse_args()
    os.environ.setdefault("GAILJAX_NO_CACHE", "1")
    result = run()
    args.out.write_text(json.dumps(result, indent=1, sort_keys=True))
    if args.compare:
        diffs = compare(json.loads(args.compare.read_text()), result)
        print("\n".join(diffs[:200]) or "identical: every tree, rule, metric and history field")
        return 1 if diffs else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
