"""Rollout throughput: a compiled depth-3 tree rolling out CartPole-v1 in JAX vs the classic stack.

Three measurements, all in the same run on the same machine:

* **classic**: ``gymnasium.make("CartPole-v1")`` stepped in a Python loop, with scikit-learn's
  ``tree.predict(obs.reshape(1, -1))`` called once per step (resetting on terminated/truncated).
* **gailjax tree**: ``gailjax.rollout.rollout_batch`` of the compiled tree under ``jax.jit``
  (``n_episodes`` static), ``E`` episodes x 500 steps. Throughput counts only valid steps
  (``traj.mask.sum()``); the padded count ``E * T`` is reported too.
* **raw gymnax**: ``gymnax.make("CartPole-v1")`` with uniformly random actions, in the same
  ``vmap``-over-episodes / ``lax.scan``-over-time shape (``env.step`` with auto-reset), returning
  the per-step obs/action/reward/done arrays. It is the floor that shows what the tree costs.

JAX timings exclude compilation (one warm-up call, then ``--repeats`` timed calls with
``block_until_ready``; the median is reported). This is a measurement script: nothing is asserted.

    python benchmarks/rollout_throughput.py                       # defaults
    python benchmarks/rollout_throughput.py --episodes 256 --classic-steps 1000   # quick
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import gymnasium
import gymnax
import jax
import jax.numpy as jnp
import numpy as np
import record  # benchmarks/record.py: results as data

from gailjax import envs as envs_lib
from gailjax import policies, rollout, trees
from gailjax.provenance import machine_info

ENV_NAME = "CartPole-v1"
SCRIPT_NAME = Path(__file__).stem
DEFAULT_OUT = Path(__file__).resolve().parent / "results" / f"{SCRIPT_NAME}.json"


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=(
            "Env steps/s of a compiled decision tree rolling out CartPole-v1 with "
            "gailjax.rollout.rollout_batch under jax.jit, vs gymnasium + sklearn predict per step "
            "in Python (the classic stack), vs raw gymnax with random actions (the floor)."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=4096,
        help="episodes per JAX batch (E); each runs the full 500-step limit (T)",
    )
    p.add_argument(
        "--classic-steps",
        type=int,
        default=5000,
        help="gymnasium steps per classic timing (resets on terminated/truncated)",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=5,
        help="timed JAX calls after one warm-up call (median reported)",
    )
    p.add_argument(
        "--classic-repeats",
        type=int,
        default=3,
        help="timed classic loops of --classic-steps each (median reported)",
    )
    p.add_argument("--depth", type=int, default=3, help="decision-tree max_depth")
    p.add_argument(
        "--ccp-alpha",
        type=float,
        default=trees.PAPER_CCP_ALPHA,
        help="cost-complexity pruning used when fitting the tree",
    )
    p.add_argument(
        "--fit-episodes",
        type=int,
        default=8,
        help="controller episodes whose (state, action) pairs the tree is fitted on",
    )
    p.add_argument("--seed", type=int, default=0, help="base seed for all PRNG keys")
    p.add_argument(
        "--target",
        type=float,
        default=1000.0,
        help="speed-up over classic that is reported as the target",
    )
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="where to write the JSON results")
    args = p.parse_args(argv)
    for name in ("episodes", "classic_steps", "repeats", "classic_repeats", "fit_episodes"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    return args


# --- the tree under test -------------------------------------------------------------------------


def fit_tree(args):
    """Fit a depth-``args.depth`` tree on the CartPole controller's (state, action) pairs."""
    expert = policies.controller(ENV_NAME)
    traj = rollout.rollout(ENV_NAME, expert, args.seed, args.fit_episodes)
    data = rollout.to_dataset(traj)
    sk_tree = trees.fit(
        data.states,
        data.actions,
        max_depth=args.depth,
        ccp_alpha=args.ccp_alpha,
        random_state=args.seed,
    )
    return sk_tree, trees.compile_tree(sk_tree), len(data)


# --- timed workloads -----------------------------------------------------------------------------


def time_jax(fn, keys, count_valid):
    """One warm-up (compile) call, then one timed call per remaining key; per-call stats."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(keys[0]))
    warmup_s = time.perf_counter() - t0
    seconds, valid = [], []
    for key in keys[1:]:
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(key))
        seconds.append(time.perf_counter() - t0)
        valid.append(count_valid(out))
        del out
    return warmup_s, seconds, valid


def bench_tree_rollout(args, compiled):
    env = envs_lib.make(ENV_NAME)
    policy = trees.as_policy(compiled, name=f"depth-{args.depth} tree")
    rollout_jit = jax.jit(rollout.rollout_batch, static_argnames=("n_episodes",))

    def run(key):
        return rollout_jit(env, policy, key, n_episodes=args.episodes)

    keys = list(jax.random.split(jax.random.key(args.seed + 1), args.repeats + 1))
    warmup_s, seconds, valid = time_jax(run, keys, lambda traj: int(np.asarray(traj.mask).sum()))
    return _summarise(
        warmup_s, seconds, valid, padded=args.episodes * env.max_steps, max_steps=env.max_steps
    )


def make_raw_gymnax(n_episodes: int, variant: str = "random"):
    """Raw gymnax CartPole as a vmap over episodes of a lax.scan over time.

    ``variant="random"``: ``env.step`` (auto-reset) with ``jax.random.randint`` actions, every
    one of the E * T steps a real environment step. ``variant="bare"``: ``env.step_env`` (no
    auto-reset) with the deterministic action ``t % 2`` and no random draws, the cheapest loop
    of this shape; steps after an episode's end are computed but not counted as valid.
    """
    env, params = gymnax.make(ENV_NAME)
    n_steps = int(params.max_steps_in_episode)
    n_actions = int(env.num_actions)

    def episode(key):
        key_reset, key_steps = jax.random.split(key)
        obs0, state0 = env.reset(key_reset, params)

        def step(carry, key_t):
            obs, state = carry
            key_act, key_env = jax.random.split(key_t)
            if variant == "random":
                action = jax.random.randint(key_act, (), 0, n_actions)
                next_obs, next_state, reward, terminated, truncated, _ = env.step(
                    key_env, state, action, params
                )
            else:
                action = (state.time % 2).astype(jnp.int32)
                next_obs, next_state, reward, terminated, _ = env.step_env(
                    key_env, state, action, params
                )
                truncated = env.is_truncated(next_state, params)
            done = jnp.logical_or(terminated, truncated)
            return (next_obs, next_state), (obs, action, reward, done)

        _, record = jax.lax.scan(step, (obs0, state0), jax.random.split(key_steps, n_steps))
        return record

    @jax.jit
    def run(key):
        return jax.vmap(episode)(jax.random.split(key, n_episodes))

    return run, n_steps


def _steps_before_first_done(out) -> int:
    done = np.asarray(out[3])  # [E, T]: step t ended its episode
    # Step t is valid iff no earlier step ended the episode.
    ended_before = np.cumsum(done, axis=1) - done
    return int((ended_before == 0).sum())


def bench_raw_gymnax(args, variant: str):
    run, n_steps = make_raw_gymnax(args.episodes, variant)
    seed = args.seed + (2 if variant == "random" else 3)
    keys = list(jax.random.split(jax.random.key(seed), args.repeats + 1))
    padded = args.episodes * n_steps
    if variant == "random":
        count = lambda out: padded  # noqa: E731  (auto-reset: every step is a real env step)
    else:
        count = _steps_before_first_done
    warmup_s, seconds, valid = time_jax(run, keys, count)
    return _summarise(warmup_s, seconds, valid, padded=padded, max_steps=n_steps)


def bench_classic(args, sk_tree):
    env = gymnasium.make(ENV_NAME)

    def loop(n_steps: int, seed: int):
        obs, _ = env.reset(seed=seed)
        episodes = 1
        t0 = time.perf_counter()
        for _ in range(n_steps):
            action = int(sk_tree.predict(obs.reshape(1, -1))[0])
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                obs, _ = env.reset()
                episodes += 1
        return time.perf_counter() - t0, episodes

    loop(min(200, args.classic_steps), args.seed)  # warm-up: imports, caches, branch predictors
    seconds, episodes = [], []
    for i in range(args.classic_repeats):
        s, n_ep = loop(args.classic_steps, args.seed + 100 + i)
        seconds.append(s)
        episodes.append(n_ep)
    env.close()
    rates = [args.classic_steps / s for s in seconds]
    return {
        "steps_per_call": args.classic_steps,
        "seconds": seconds,
        "episodes_started": episodes,
        "median_seconds": statistics.median(seconds),
        "steps_per_s": statistics.median(rates),
        "us_per_step": 1e6 / statistics.median(rates),
    }


def _summarise(warmup_s, seconds, valid, *, padded, max_steps):
    rates = [v / s for v, s in zip(valid, seconds, strict=True)]
    padded_rates = [padded / s for s in seconds]
    return {
        "warmup_compile_seconds": warmup_s,
        "seconds": seconds,
        "valid_steps": valid,
        "padded_steps": padded,
        "max_steps": max_steps,
        "median_seconds": statistics.median(seconds),
        "steps_per_s": statistics.median(rates),
        "padded_steps_per_s": statistics.median(padded_rates),
        "mean_episode_length": statistics.mean(valid) / (padded / max_steps),
    }


# --- report --------------------------------------------------------------------------------------


def main(argv=None) -> int:
    args = parse_args(argv)
    info = machine_info()
    print(
        f"{SCRIPT_NAME}: {ENV_NAME}, depth-{args.depth} tree, E={args.episodes} episodes, "
        f"backend={info['jax_backend']}, {info['cpu_count']} CPUs",
        flush=True,
    )

    sk_tree, compiled, n_fit = fit_tree(args)
    print(
        f"tree: fitted on {n_fit} controller pairs, depth {sk_tree.get_depth()}, "
        f"{sk_tree.get_n_leaves()} leaves",
        flush=True,
    )

    print("timing classic (gymnasium + sklearn predict per step) ...", flush=True)
    classic = bench_classic(args, sk_tree)
    print("timing gailjax tree rollout ...", flush=True)
    tree_res = bench_tree_rollout(args, compiled)
    print("timing raw gymnax (random actions, auto-reset) ...", flush=True)
    raw = bench_raw_gymnax(args, "random")
    print("timing raw gymnax (bare step_env, no RNG, no reset) ...", flush=True)
    bare = bench_raw_gymnax(args, "bare")

    speedup = tree_res["steps_per_s"] / classic["steps_per_s"]
    tree_over_raw = tree_res["steps_per_s"] / raw["steps_per_s"]
    tree_over_raw_padded = tree_res["padded_steps_per_s"] / raw["padded_steps_per_s"]
    tree_over_bare_padded = tree_res["padded_steps_per_s"] / bare["padded_steps_per_s"]
    met = speedup >= args.target

    batch = f"{args.episodes}x{tree_res['max_steps']}"
    rows = [
        (
            "classic: gymnasium + sklearn.predict/step",
            classic["steps_per_s"],
            None,
            classic["median_seconds"],
            f"{args.classic_steps} steps",
        ),
        (
            "gailjax tree: jit(rollout_batch)",
            tree_res["steps_per_s"],
            tree_res["padded_steps_per_s"],
            tree_res["median_seconds"],
            batch,
        ),
        (
            "raw gymnax: random actions, auto-reset",
            raw["steps_per_s"],
            raw["padded_steps_per_s"],
            raw["median_seconds"],
            batch,
        ),
        (
            "(extra) raw gymnax: bare step_env, t%2",
            bare["steps_per_s"],
            bare["padded_steps_per_s"],
            bare["median_seconds"],
            batch,
        ),
    ]
    print()
    print(f"{'workload':<44} {'valid steps/s':>15} {'padded steps/s':>15} {'median s':>10}  batch")
    print("-" * 100)
    for name, rate, padded_rate, secs, size in rows:
        padded_txt = f"{padded_rate:>15,.0f}" if padded_rate is not None else f"{'-':>15}"
        print(f"{name:<44} {rate:>15,.0f} {padded_txt} {secs:>10.4f}  {size}")
    print("-" * 100)
    print(
        f"tree rollout: mean episode length {tree_res['mean_episode_length']:.1f} / "
        f"{tree_res['max_steps']} (valid {statistics.median(tree_res['valid_steps']):,.0f} of "
        f"{tree_res['padded_steps']:,} padded steps); compile+first call "
        f"{tree_res['warmup_compile_seconds']:.2f} s (excluded)"
    )
    print(f"classic: {classic['us_per_step']:.1f} us/step")
    print(
        f"speed-up gailjax tree vs classic (valid steps/s): {speedup:,.0f}x  "
        f"(target >= {args.target:,.0f}x: {'MET' if met else 'NOT MET'})"
    )
    print(
        f"tree rollout / raw gymnax random (valid steps/s): {tree_over_raw:.3f}  "
        f"(padded steps/s: {tree_over_raw_padded:.3f})"
    )
    print(f"tree rollout / bare gymnax step_env (padded steps/s): {tree_over_bare_padded:.3f}")
    print(
        "note: the random-action loop pays for per-step threefry draws (randint + auto-reset "
        "uniform) that the deterministic tree rollout does not; the bare loop has neither."
    )

    payload = {
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
        "tree": {
            "fit_pairs": n_fit,
            "depth": int(sk_tree.get_depth()),
            "n_leaves": int(sk_tree.get_n_leaves()),
            "rules": trees.rules(compiled, envs_lib.make(ENV_NAME).feature_names),
        },
        "classic": classic,
        "gailjax_tree": tree_res,
        "raw_gymnax_random": raw,
        "speedup_vs_classic": speedup,
        "target_speedup": args.target,
        "target_met": met,
        "tree_over_raw_gymnax": tree_over_raw,
        "tree_over_raw_gymnax_padded": tree_over_raw_padded,
        "raw_gymnax_bare": bare,
        "tree_over_bare_gymnax_padded": tree_over_bare_padded,
    }
    table = record.table(
        f"{ENV_NAME} rollouts of a depth-{sk_tree.get_depth()} tree",
        ["workload", "valid steps/s", "padded steps/s", "median s", "batch"],
        [
            [
                name,
                f"{rate:,.0f}",
                "-" if padded_rate is None else f"{padded_rate:,.0f}",
                f"{secs:.4f}",
                size,
            ]
            for name, rate, padded_rate, secs, size in rows
        ],
        note=(
            f"The tree rollout is {speedup:,.0f}x the classic stack (target >= "
            f"{args.target:,.0f}x) and {tree_over_bare_padded:.2f}x the bare gymnax loop's "
            "padded steps/s."
        ),
    )
    record.save(args.out, SCRIPT_NAME, payload, [table], argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
