"""Fixed-seed GAIL groups, trees and histories to JSON, and a comparison of two such files: to
check that a speed change leaves the results identical (or equal to float32 rounding).

Two lockstep groups of four members (all options, none, two mixes), depth 2, 3 epochs x 50
discriminator steps, on MountainCar-v0 and CartPole-v1, seeds 0-3, compilation cache off.

    PYTHONPATH=/work/main python benchmarks/gail_fixed_seed.py --out before.json  # old code
    python benchmarks/gail_fixed_seed.py --out after.json --compare before.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

OPTIONS = [(1, 1, 1, 1), (0, 0, 0, 0), (1, 0, 1, 0), (0, 1, 0, 1)]
FIELDS = ("own_generator_trajectories", "access_to_expert", "sample_with_cost")
FIELDS += ("discriminate_with_cost",)


def run() -> dict:
    import numpy as np

    from gailjax.algorithms.gail import GAILConfig, gail_group
    from gailjax.experts.zoo import zoo_expert

    out = {}
    for env in ["MountainCar-v0", "CartPole-v1"]:
        members = [
            (
                GAILConfig(
                    depth=2, epochs=3, disc_steps=50, **dict(zip(FIELDS, map(bool, o), strict=True))
                ),
                seed,
            )
            for seed, o in enumerate(OPTIONS)
        ]
        out[env] = [
            {
                "tree": {
                    k: np.asarray(getattr(r.arrays, k)).tolist()
                    for k in ("feature", "threshold", "is_split", "leaf_action")
                },
                "reward": r.selected.reward.mean,
                "history": r.history,
            }
            for r in gail_group(env, zoo_expert(env), members)
        ]
    return out


def compare(a: dict, b: dict) -> bool:
    """Prints, per member: tree identical or not, and the largest relative history change."""
    all_trees = True
    for env in a:
        for i, (x, y) in enumerate(zip(a[env], b[env], strict=True)):
            worst, n = 0.0, 0
            for hx, hy in zip(x["history"], y["history"], strict=True):
                for k, v in hx.items():
                    if v != hy[k]:
                        n += 1
                        worst = max(worst, abs(v - hy[k]) / max(abs(v), 1e-30))
            same = x["tree"] == y["tree"] and x["reward"] == y["reward"]
            all_trees &= same
            print(
                f"{env} member {i}: tree and selected reward {'identical' if same else 'DIFFER'}; "
                f"{n} history numbers differ, largest relative difference {worst:.2g}"
            )
    return all_trees


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--compare", type=Path, default=None, help="an earlier --out file")
    args = parser.parse_args(argv)
    os.environ["GAILJAX_NO_CACHE"] = "1"
    result = run()
    args.out.write_text(json.dumps(result, default=float))
    print(f"wrote {args.out}")
    if args.compare:
        return 0 if compare(json.loads(args.compare.read_text()), result) else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
