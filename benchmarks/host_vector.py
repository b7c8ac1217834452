"""SyncVectorEnv against AsyncVectorEnv for the host backend (gailjax.host).

For each environment and batch size: the wall time of a host rollout (``gailjax.rollout`` on
a gymnasium env) with each kind of vector environment, warm (after one rollout that compiles
the policy's step and starts the copies), and the valid environment steps per second. The
policy: the zoo DQN on CartPole-v1 (every episode 500 steps), a two-action heuristic on
LunarLander-v3 (needs the box2d extra). The timings include the host loop's padding: the
vector env steps every copy until the longest episode ends.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import record  # benchmarks/record.py: results as data

import gailjax as gj
from gailjax import envs, host, rollout

SCRIPT_NAME = Path(__file__).stem
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / f"{SCRIPT_NAME}.json"


def _lander(obs):
    fire = obs[3] < -0.3  # falling fast: fire the main engine
    return jnp.where(fire, jnp.array([0.0, 0.0, 1.0, 0.0]), jnp.array([1.0, 0.0, 0.0, 0.0]))


def _spec(env_id: str, vector: str):
    """The env's spec with the given vector env (``make`` always takes the synchronous one)."""
    host_env, obs_dim, space = host.from_id(env_id, vector)
    known = envs._KNOWN.get(env_id, (None, None))
    return envs._host_spec(host_env, obs_dim, space, env_id, None, None, known)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description="Time host rollouts with gymnasium's SyncVectorEnv and AsyncVectorEnv.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--sizes", default="16,100", help="batch sizes (episodes = copies)")
    p.add_argument("--envs", default="CartPole-v1,LunarLander-v3", help="gymnasium ids")
    p.add_argument("--repeats", type=int, default=2, help="timed rollouts per row")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="where to write the JSON results")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    experts = {
        "CartPole-v1": gj.zoo_expert("CartPole-v1"),
        "LunarLander-v3": gj.expert_from_function(_lander, obs_dim=8, n_actions=4),
    }
    rows = []
    print(f"{'env':16} {'n':>4} {'vector':6} {'median s':>9} {'steps':>7} {'steps/s':>9}")
    for env_id in args.envs.split(","):
        for n in (int(s) for s in args.sizes.split(",")):
            for vector in host.VECTOR_MODES:
                spec = _spec(env_id, vector)
                rollout.rollout(spec, experts[env_id], 0, n)  # compile, start the copies
                times, steps = [], []
                for r in range(args.repeats):
                    started = time.perf_counter()
                    traj = rollout.rollout(spec, experts[env_id], r + 1, n)
                    times.append(time.perf_counter() - started)
                    steps.append(int(np.asarray(traj.mask).sum()))
                spec.env.close()
                median = statistics.median(times)
                rate = statistics.median(s / t for s, t in zip(steps, times, strict=True))
                rows.append(
                    {
                        "env": env_id,
                        "n": n,
                        "vector": vector,
                        "seconds": times,
                        "steps": steps,
                        "steps_per_s": rate,
                    }
                )
                print(
                    f"{env_id:16} {n:>4} {vector:6} {median:9.2f} {steps[-1]:>7} {rate:9.0f}",
                    flush=True,
                )
    by = {(r["env"], r["n"], r["vector"]): r["steps_per_s"] for r in rows}
    cells = []
    for env_id, n in dict.fromkeys((r["env"], r["n"]) for r in rows):
        sync, asynchronous = by.get((env_id, n, "sync")), by.get((env_id, n, "async"))
        ratio = "-" if not (sync and asynchronous) else f"{sync / asynchronous:.1f}x"
        cells.append([env_id, n, f"{sync or 0:,.0f}", f"{asynchronous or 0:,.0f}", ratio])
    table = record.table(
        "Host rollouts: valid steps per second with each vector environment (warm)",
        ["env", "episodes (copies)", "SyncVectorEnv", "AsyncVectorEnv", "sync / async"],
        cells,
        note="The host backend uses the faster one (gailjax.host).",
    )
    payload = {
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "rows": rows,
    }
    record.save(args.out, SCRIPT_NAME, payload, [table], argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
