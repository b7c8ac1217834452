"""One paper-configuration GAIL run: gailjax against the classic stack, and GAIL tree quality.

Speed (side by side, same run): the paper's configuration (depth 3, all four options, 10 epochs
x 500 discriminator steps, 50-episode evaluations, one expert episode) on each environment,

* **gailjax**: ``gailjax.algorithms.gail`` (jitted rollouts, discriminator, sampling,
  evaluation; the host only fits the trees). Timed twice: the first run in a fresh process
  (compilation included) and a second run with another seed (compiled: what every run of a
  sweep costs).
* **classic**: the original code's structure, written here from scratch: gymnasium stepped in
  Python, ``sklearn.predict`` and the expert's Q-network (numpy) called once per step, and an
  eagerly stepped discriminator of the same architecture in numpy (manual backprop, Adam,
  dropout), one full-batch step per Python iteration. numpy is faster than eager TensorFlow at
  this size, so the ratio is conservative.

Quality (on the zoo experts, not asserted): the best GAIL tree at depth <= 3 over a few seeds,
with all options on, evaluated over 500 episodes (95% interval) with fidelity on 100 expert
episodes, against the paper's published numbers.

    python benchmarks/gail_run.py                         # CartPole-v1 speed + quality on all 3
    python benchmarks/gail_run.py --speed-envs all        # speed on all three (classic: minutes)
    python benchmarks/gail_run.py --quality-seeds 0       # speed only
    python benchmarks/gail_run.py --speed-envs none --quality-seeds 0   # the CLI's wall time only

CLI (``--cli-envs``, default CartPole-v1; ``none`` to skip): the wall time of the command line
itself, Python start-up included, as a user meets it: ``python -m gailjax extract --algo gail
--all-options --env ENV`` in a fresh process, **cold** (an empty compilation cache: a fresh
``GAILJAX_CACHE_DIR``) and **warm** (a second fresh process, the cache the first one filled);
then ``python -m gailjax extract`` (the README's default: BC on CartPole-v1) warm.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium
import jax
import numpy as np
import record  # benchmarks/record.py: results as data

from gailjax import costs, envs, protocol
from gailjax.algorithms import GAILConfig, gail
from gailjax.experts import zoo
from gailjax.sweep.tables import mean_ci95
from gailjax.trees import PAPER_CCP_ALPHA, fit

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "gail_run.json"
PAPER = {  # the paper's best GAIL tree (depth <= 3): return, fidelity
    "CartPole-v1": (498.2, 0.617),
    "MountainCar-v0": (-116.88, 0.952),
    "Acrobot-v1": (-95.89, 0.847),
}
TARGETS = {"CartPole-v1": (495, 0.864), "MountainCar-v0": (-110, 0.952), "Acrobot-v1": (-85, 0.847)}
ALL_ON = dict(
    own_generator_trajectories=True,
    access_to_expert=True,
    sample_with_cost=True,
    discriminate_with_cost=True,
)


# --- the classic stack -------------------------------------------------------------------------


class NumpyQ:
    """The zoo expert's Q-network, evaluated with numpy one state at a time."""

    def __init__(self, expert):
        params = jax.tree.map(np.asarray, expert.params)["params"]
        module = expert.values_fn.module
        self.layers = [
            (params[f"Dense_{i}"]["kernel"], params[f"Dense_{i}"]["bias"])
            for i in range(len(module.hidden) + 1)
        ]
        self.offset = np.zeros(1) if module.obs_offset is None else np.asarray(module.obs_offset)
        self.scale = np.ones(1) if module.obs_scale is None else np.asarray(module.obs_scale)

    def __call__(self, obs):
        x = (np.asarray(obs, np.float32) - self.offset) / self.scale
        for kernel, bias in self.layers[:-1]:
            x = np.maximum(x @ kernel + bias, 0.0)
        kernel, bias = self.layers[-1]
        return x @ kernel + bias


class NumpyDiscriminator:
    """Dense(32, relu) -> Dense(32) -> LeakyReLU(0.05) -> Dropout(0.2) -> Dense(1, sigmoid)."""

    def __init__(self, dim, rng):
        def dense(n_in, n_out):
            limit = np.sqrt(6 / (n_in + n_out))
            return [rng.uniform(-limit, limit, (n_in, n_out)), np.zeros(n_out)]

        self.params = dense(dim, 32) + dense(32, 32) + dense(32, 1)
        self.m = [np.zeros_like(p) for p in self.params]
        self.v = [np.zeros_like(p) for p in self.params]
        self.t = 0
        self.rng = rng

    def logits(self, x, train=False):
        w1, b1, w2, b2, w3, b3 = self.params
        h1 = np.maximum(x @ w1 + b1, 0)
        z2 = h1 @ w2 + b2
        h2 = np.where(z2 > 0, z2, 0.05 * z2)
        keep = (self.rng.random(h2.shape) >= 0.2) / 0.8 if train else 1.0
        h2d = h2 * keep
        return (h2d @ w3 + b3)[:, 0], (x, h1, z2, h2d, keep)

    def step(self, xe, xg, lr=1e-3):
        grads = [np.zeros_like(p) for p in self.params]
        for x, label in ((xe, 1.0), (xg, 0.0)):
            logit, (x_in, h1, z2, h2d, keep) = self.logits(x, train=True)
            d_logit = (1 / (1 + np.exp(-logit)) - label)[:, None] / len(x)
            w1, b1, w2, b2, w3, b3 = self.params
            grads[4] += h2d.T @ d_logit
            grads[5] += d_logit.sum(0)
            d_h2 = (d_logit @ w3.T) * keep
            d_z2 = d_h2 * np.where(z2 > 0, 1.0, 0.05)
            grads[2] += h1.T @ d_z2
            grads[3] += d_z2.sum(0)
            d_z1 = (d_z2 @ w2.T) * (h1 > 0)
            grads[0] += x_in.T @ d_z1
            grads[1] += d_z1.sum(0)
        self.t += 1
        for i, g in enumerate(grads):
            self.m[i] = 0.9 * self.m[i] + 0.1 * g
            self.v[i] = 0.999 * self.v[i] + 0.001 * g * g
            m_hat = self.m[i] / (1 - 0.9**self.t)
            v_hat = self.v[i] / (1 - 0.999**self.t)
            self.params[i] -= lr * m_hat / (np.sqrt(v_hat) + 1e-7)

    def prob(self, x):
        return 1 / (1 + np.exp(-self.logits(x)[0]))


def classic_episode(env, act, seed):
    obs, _ = env.reset(seed=seed)
    states, actions, total, done = [], [], 0.0, False
    while not done:
        a = act(obs)
        states.append(obs)
        actions.append(a)
        obs, reward, terminated, truncated, _ = env.step(a)
        total += reward
        done = terminated or truncated
    return np.array(states, np.float32), np.array(actions), total


def classic_gail(name, expert_q, depth=3, epochs=10, disc_steps=500, n_eval=50, seed=0):
    """The original code's loop: per-step Python, per-step sklearn and expert calls."""
    rng = np.random.default_rng(seed)
    env = gymnasium.make(name)
    counter = iter(range(10**9))

    def expert_act(obs):
        return int(np.argmax(expert_q(obs)))

    def cost(states):
        q = np.stack([expert_q(s) for s in states])
        return q.max(1) - q.min(1)

    def evaluate(act):
        returns = [classic_episode(env, act, next(counter))[2] for _ in range(n_eval)]
        return float(np.mean(returns)), float(np.std(returns))

    expert_mean, expert_std = evaluate(expert_act)
    es, ea, _ = classic_episode(env, expert_act, next(counter))
    start = np.stack([env.reset(seed=next(counter))[0] for _ in range(2)])
    tree = fit(start, [0, 1], max_depth=depth, ccp_alpha=PAPER_CCP_ALPHA)
    disc = NumpyDiscriminator(es.shape[1] + 2, rng)
    candidates = []
    for _ in range(epochs):

        def tree_act(obs, t=tree):
            return int(t.predict(obs.reshape(1, -1))[0])

        mean, std = evaluate(tree_act)
        candidates.append(mean)
        if mean >= expert_mean and std <= expert_std:
            break
        n = len(es)
        n_val = n // 5
        gs, ga = [], []
        while sum(len(s) for s in gs) < n:
            s, a, _ = classic_episode(env, tree_act, next(counter))
            gs.append(s)
            ga.append(a)
        gs, ga = np.concatenate(gs)[:n], np.concatenate(ga)[:n]
        xe = np.column_stack([es, ea, cost(es)])
        xg = np.column_stack([gs, ga, cost(gs)])
        for _ in range(disc_steps):
            disc.step(xe[n_val:], xg[n_val:])
        pool_s, pool_a = np.concatenate([es, gs]), np.concatenate([ea, ga])
        pool_x = np.concatenate([xe, xg])
        c = np.maximum(pool_x[:, -1], 0)
        draw = rng.choice(2 * n, size=2 * n, p=c / c.sum())
        pool_s, pool_a, pool_x = pool_s[draw], pool_a[draw], pool_x[draw]
        keep = rng.random(2 * n) < disc.prob(pool_x)
        if keep.any():
            tree = fit(pool_s[keep], pool_a[keep], max_depth=depth, ccp_alpha=PAPER_CCP_ALPHA)
        s, _, _ = classic_episode(
            env, lambda o, t=tree: int(t.predict(o.reshape(1, -1))[0]), next(counter)
        )
        es = np.concatenate([es, s])
        ea = np.concatenate([ea, [expert_act(x) for x in s]])
    return max(candidates)


# --- the benchmark ------------------------------------------------------------------------------


def time_gailjax(name, expert, config, seed):
    started = time.perf_counter()
    extraction = gail(name, expert, config, seed=seed)
    return time.perf_counter() - started, extraction


def time_cli(arguments: list[str], cache_dir: Path, out: Path) -> float:
    """Wall seconds of ``python -m gailjax ARGUMENTS --out OUT`` in a fresh process with the
    compilation cache in ``cache_dir``."""
    env = {k: v for k, v in os.environ.items() if k != "GAILJAX_NO_CACHE"}
    env["GAILJAX_CACHE_DIR"] = str(cache_dir)
    started = time.perf_counter()
    run = subprocess.run(
        [sys.executable, "-m", "gailjax", *arguments, "--out", str(out)],
        env=env,
        capture_output=True,
        text=True,
    )
    seconds = time.perf_counter() - started
    if run.returncode != 0:
        raise SystemExit(f"gailjax {' '.join(arguments)} failed:\n{run.stderr[-3000:]}")
    return seconds


def cli_times(name: str) -> dict:
    """The CLI's all-options GAIL extraction on ``name``, cold then warm; BC's default warm."""
    gail_args = ["extract", "--algo", "gail", "--all-options", "--env", name]
    with tempfile.TemporaryDirectory() as tmp:
        cache_dir, tmp = Path(tmp) / "cache", Path(tmp)
        cold = time_cli(gail_args, cache_dir, tmp / "cold")
        warm = time_cli(gail_args, cache_dir, tmp / "warm")
        time_cli(["extract"], cache_dir, tmp / "bc-fill")
        bc_warm = time_cli(["extract"], cache_dir, tmp / "bc-warm")
        entries = sum(1 for p in cache_dir.iterdir() if p.is_file())
    return {
        "env": name,
        "command": "python -m gailjax " + " ".join(gail_args),
        "gail_all_options_cold_s": cold,
        "gail_all_options_warm_s": warm,
        "extract_default_warm_s": bc_warm,
        "cache_entries": entries,
    }


def quality(name, expert, seeds, n_episodes):
    best = None
    for depth in (1, 2, 3):
        for seed in seeds:
            ex = gail(name, expert, GAILConfig(depth=depth, **ALL_ON), seed=seed)
            score = ex.selected.reward.mean  # Follow-The-Leader's, on selection episodes
            if best is None or score > best[0]:
                best = (score, depth, seed, ex)
    _, depth, seed, ex = best  # chosen on selection episodes; reported on evaluation ones
    test_set = protocol.expert_test_set(name, expert, seed=0, n_episodes=100)
    m = protocol.evaluate_tree(
        name, expert, ex, seed=seed, n_episodes=n_episodes, test_set=test_set
    ).record
    fid = m.fidelity_expert_states
    _, half_width = mean_ci95(m.reward.returns)
    return {
        "env": name,
        "depth": depth,
        "seed": seed,
        "selected": ex.config["selected"],
        "return_mean": m.reward.mean,
        "return_std": m.reward.std,
        "return_ci95": half_width,
        "n_episodes": m.reward.n_episodes,
        "fidelity_expert_states": fid,
        "fidelity_own_states": m.fidelity_own_states,
        "n_leaves": ex.arrays.n_leaves,
    }


def tables(speed: list[dict], cli: list[dict], quality_rows: list[dict]) -> list[dict]:
    """The speed table, the command line's wall times and the quality table, each if measured."""
    out = []
    if speed:
        out.append(
            record.table(
                "The paper's GAIL configuration (depth 3, all options), gailjax against the "
                "classic stack, same run",
                [
                    "environment",
                    "classic s",
                    "gailjax s",
                    "(1st run, compiling)",
                    "speed-up",
                    "(1st run)",
                ],
                [
                    [
                        r["env"],
                        f"{r['classic_s']:.1f}",
                        f"{r['gailjax_compiled_s']:.2f}",
                        f"{r['gailjax_first_s']:.2f}",
                        f"{r['speedup_compiled']:.0f}x",
                        f"{r['speedup_first']:.0f}x",
                    ]
                    for r in speed
                ],
                note="Target: >= 100x.",
            )
        )
    if cli:
        out.append(
            record.table(
                "The command line's wall time, fresh processes (Python's start included)",
                [
                    "command",
                    "cold s (target <= 15)",
                    "warm s (target <= 5)",
                    "`gailjax extract` warm s (target <= 5)",
                    "cache entries",
                ],
                [
                    [
                        f"`{r['command']}`",
                        f"{r['gail_all_options_cold_s']:.1f}",
                        f"{r['gail_all_options_warm_s']:.1f}",
                        f"{r['extract_default_warm_s']:.1f}",
                        r["cache_entries"],
                    ]
                    for r in cli
                ],
            )
        )
    if quality_rows:
        out.append(
            record.table(
                "The best GAIL tree at depth <= 3, all options, zoo experts (chosen on selection "
                "episodes, reported on evaluation episodes)",
                [
                    "environment",
                    "depth",
                    "return (95% CI)",
                    "fidelity",
                    "own-state fidelity",
                    "paper",
                    "target",
                ],
                [
                    [
                        r["env"],
                        r["depth"],
                        f"{r['return_mean']:.2f} ± {r['return_ci95']:.2f}",
                        f"{r['fidelity_expert_states']:.1%}",
                        f"{r['fidelity_own_states']:.1%}",
                        f"{PAPER[r['env']][0]} / {PAPER[r['env']][1]:.1%}",
                        f"{TARGETS[r['env']][0]} / {TARGETS[r['env']][1]:.1%}",
                    ]
                    for r in quality_rows
                ],
            )
        )
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description="GAIL (paper configuration) in gailjax vs the classic stack; tree quality.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--speed-envs", default="CartPole-v1", help="comma-separated environments to time, or 'all'"
    )
    parser.add_argument(
        "--quality-seeds",
        type=int,
        default=2,
        help="seeds per depth for the quality table (0: skip it)",
    )
    parser.add_argument("--quality-episodes", type=int, default=500)
    parser.add_argument(
        "--cli-envs",
        default="CartPole-v1",
        help="comma-separated environments to time the command line on, or 'all' or 'none'",
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = parser.parse_args(argv)

    def env_list(text):
        if text == "none":
            return []
        return list(envs.ENV_NAMES) if text == "all" else text.split(",")

    speed_envs = env_list(args.speed_envs)
    config = GAILConfig(depth=3, **ALL_ON)

    speed = []
    for name in speed_envs:
        expert = zoo.zoo_expert(name)
        costs.action_costs(expert, np.zeros((1, envs.make(name).obs_dim), np.float32))
        first, _ = time_gailjax(name, expert, config, seed=0)
        second, ex = time_gailjax(name, expert, config, seed=1)
        print(
            f"{name}: gailjax first run {first:.2f} s (with compilation), "
            f"second run {second:.2f} s; timing the classic stack ...",
            flush=True,
        )
        started = time.perf_counter()
        classic_best = classic_gail(name, NumpyQ(expert))
        classic = time.perf_counter() - started
        speed.append(
            {
                "env": name,
                "gailjax_first_s": first,
                "gailjax_compiled_s": second,
                "classic_s": classic,
                "speedup_compiled": classic / second,
                "speedup_first": classic / first,
                "gailjax_best_selection_return": max(c.reward.mean for c in ex.candidates),
                "classic_best_selection_return": classic_best,
            }
        )

    print()
    print(
        f"{'environment':<16} {'classic s':>10} {'gailjax s':>10} {'(1st run)':>10} "
        f"{'speed-up':>9} {'(1st run)':>10}"
    )
    for r in speed:
        print(
            f"{r['env']:<16} {r['classic_s']:>10.1f} {r['gailjax_compiled_s']:>10.2f} "
            f"{r['gailjax_first_s']:>10.2f} {r['speedup_compiled']:>8.0f}x "
            f"{r['speedup_first']:>9.0f}x"
        )
    print("target: >= 100x")

    cli = []
    for name in env_list(args.cli_envs):
        print(f"\ncommand line on {name}: cold, then warm ...", flush=True)
        cli.append(cli_times(name))
    for r in cli:
        print(
            f"{r['command']}: cold {r['gail_all_options_cold_s']:.1f} s (target <= 15), warm "
            f"{r['gail_all_options_warm_s']:.1f} s (target <= 5); `gailjax extract` warm "
            f"{r['extract_default_warm_s']:.1f} s (target <= 5); {r['cache_entries']} cache entries"
        )

    table = []
    if args.quality_seeds > 0:
        print("\nquality: best GAIL tree at depth <= 3, all options, zoo experts ...", flush=True)
        for name in envs.ENV_NAMES:
            table.append(
                quality(
                    name, zoo.zoo_expert(name), range(args.quality_seeds), args.quality_episodes
                )
            )
        print(
            f"\n{'environment':<16} {'depth':>5} {'return (95% CI)':>24} {'fidelity':>9} "
            f"{'own-state fid.':>14} {'paper':>18} {'target':>14}"
        )
        for r in table:
            paper_r, paper_f = PAPER[r["env"]]
            target_r, target_f = TARGETS[r["env"]]
            ret = f"{r['return_mean']:.2f} +- {r['return_ci95']:.2f}"
            print(
                f"{r['env']:<16} {r['depth']:>5} {ret:>24} {r['fidelity_expert_states']:>9.1%} "
                f"{r['fidelity_own_states']:>14.1%} {paper_r:>9} / {paper_f:.1%} "
                f"{target_r:>6} / {target_f:.1%}"
            )

    payload = {"speed": speed, "cli": cli, "quality": table}
    record.save(args.out, "gail_run", payload, tables(speed, cli, table), argv)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
