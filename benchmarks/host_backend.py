"""The host backend against the classic stack and the JAX backend, side by side in one run.

On CartPole-v1, for a depth-3 tree (fitted on the zoo expert's states) and for the zoo expert:

- classic: ``gymnasium.make("CartPole-v1")`` stepped one env at a time in Python, the policy
  called once per step (the tree: ``sklearn.predict(obs.reshape(1, -1))``; the expert: its
  jitted network on one observation), a reset at the end of each episode;
- host: ``gailjax.rollout`` on ``gymnasium:CartPole-v1`` (gymnasium's ``SyncVectorEnv`` of one
  copy per episode, stepped on the host; the policy called once per step for the whole batch
  as one jitted call);
- jax: ``gailjax.rollout`` on ``CartPole-v1`` (gymnax: the whole batch in one ``jit``).

Valid environment steps per second (warm: one call first compiles), and the ratios the targets
name: host >= 10x classic. Not asserted.

    python benchmarks/host_backend.py                  # 100 episodes, 5000 classic steps
    python benchmarks/host_backend.py --episodes 16 --classic-steps 1000   # quick
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import record  # benchmarks/record.py: results as data

import gailjax as gj
from gailjax import rollout, trees

SCRIPT_NAME = Path(__file__).stem
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / f"{SCRIPT_NAME}.json"


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    p.add_argument("--episodes", type=int, default=100, help="episodes per batched rollout")
    p.add_argument("--classic-steps", type=int, default=5000, help="steps per classic timing")
    p.add_argument("--repeats", type=int, default=3, help="timed calls (median reported)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    return p.parse_args(argv)


def classic(step_policy, n_steps: int, seed: int = 0) -> float:
    """Valid steps per second of one gymnasium env stepped in Python, one call per step."""
    env = gymnasium.make("CartPole-v1")
    obs, _ = env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(n_steps):
        obs, _, terminated, truncated, _ = env.step(step_policy(obs))
        if terminated or truncated:
            obs, _ = env.reset()
    return n_steps / (time.perf_counter() - start)


def batched(env, policy, episodes: int, repeats: int) -> tuple[float, float]:
    """Valid steps per second of gailjax's rollout (median over ``repeats``, warm), and the
    mean return."""
    traj = rollout.rollout(env, policy, jax.random.key(0), episodes)  # compiles, starts
    jax.block_until_ready(traj.returns)
    rates = []
    for r in range(repeats):
        start = time.perf_counter()
        traj = rollout.rollout(env, policy, jax.random.key(r + 1), episodes)
        jax.block_until_ready(traj.returns)
        rates.append(float(np.asarray(traj.mask).sum()) / (time.perf_counter() - start))
    return statistics.median(rates), float(np.asarray(traj.returns).mean())


def main(argv=None) -> int:
    args = parse_args(argv)
    expert = gj.zoo_expert("CartPole-v1")
    data = rollout.rollout("CartPole-v1", expert, jax.random.key(123), 10)
    mask = np.asarray(data.mask)
    sk_tree = trees.fit(
        np.asarray(data.obs)[mask], np.asarray(data.actions)[mask], max_depth=3, ccp_alpha=0.0
    )
    arrays = trees.compile_tree(sk_tree, 3)
    jax_env, host_env = gj.make("CartPole-v1"), gj.make("gymnasium:CartPole-v1")
    act = jax.jit(expert.act)
    key = jax.random.key(0)
    policies = {
        "depth-3 tree": (
            trees.as_policy(arrays, space=jax_env.action_space),
            lambda obs: int(sk_tree.predict(obs.reshape(1, -1))[0]),
        ),
        "zoo expert (DQN)": (expert, lambda obs: int(act(jnp.asarray(obs, jnp.float32), key))),
    }
    rows, payload = [], {}
    for name, (policy, per_step) in policies.items():
        per_step(np.zeros(4, np.float32))  # compiles the expert's single-state call
        c = statistics.median(classic(per_step, args.classic_steps) for _ in range(args.repeats))
        h, h_return = batched(host_env, policy, args.episodes, args.repeats)
        j, j_return = batched(jax_env, policy, args.episodes, args.repeats)
        payload[name] = {
            "classic_steps_per_s": c,
            "host_steps_per_s": h,
            "jax_steps_per_s": j,
            "host_mean_return": h_return,
            "jax_mean_return": j_return,
        }
        rows.append([name, f"{c:,.0f}", f"{h:,.0f}", f"{j:,.0f}", f"{h / c:.1f}x", f"{j / h:.0f}x"])
        print(
            f"{name}: classic {c:,.0f} steps/s, host {h:,.0f} ({h / c:.1f}x classic), "
            f"jax {j:,.0f} ({j / h:.0f}x host); mean return host {h_return:.1f}, jax "
            f"{j_return:.1f}",
            flush=True,
        )
    table = record.table(
        f"CartPole-v1: valid environment steps per second, {args.episodes} episodes per "
        f"batched rollout, {args.classic_steps} classic steps",
        ["policy", "classic", "host backend", "JAX backend", "host / classic", "JAX / host"],
        rows,
        note="Target: host >= 10x classic (batched policy calls and a vector env against one "
        "env and one call per step).",
    )
    record.save(args.out, SCRIPT_NAME, {"args": vars(args), "rows": payload}, [table], argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
