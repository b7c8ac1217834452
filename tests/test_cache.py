"""The persistent compilation cache: a second process reuses what the first compiled, gives
the same numbers, and a cache that never hits is reported."""

import json
import os
import subprocess
import sys

import pytest

from gailjax import cache

EXTRACTION_SCRIPT = """
import json, sys
import jax
import numpy as np
from gailjax import cache, protocol
from gailjax.algorithms import behavioural_cloning, gail
from gailjax.experts.zoo import zoo_expert
cache.enable()
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # cache even quick ones
expert = zoo_expert("MountainCar-v0")
if sys.argv[1] == "gail":
    ex = gail("MountainCar-v0", expert, depth=1, epochs=2, disc_steps=5, selection_episodes=2,
              access_to_expert=True, seed=3)
else:
    ex = behavioural_cloning("MountainCar-v0", expert, depth=2, seed=3)
m = protocol.evaluate_tree("MountainCar-v0", expert, ex, seed=3, n_episodes=3,
                            n_test_episodes=3).record.to_dict() if sys.argv[1] == "gail" else {}
print(json.dumps({**cache.stats(), "history": ex.history, "metrics": m,
                  "expert_returns": np.asarray(ex.expert_data_returns).tolist(),
                  "rewards": [c.reward.mean for c in ex.candidates if c.reward is not None],
                  "tree": [np.asarray(getattr(ex.arrays, k)).tolist()
                           for k in ("feature", "threshold", "leaf_action")]}))
"""


def _run(env, algorithm="bc"):
    run = subprocess.run(
        [sys.executable, "-c", EXTRACTION_SCRIPT, algorithm],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1])


def _same_results(a, b):
    assert a["tree"] and a["expert_returns"]
    for what in ("tree", "rewards", "history", "metrics", "expert_returns"):
        assert b[what] == a[what], what


def test_a_second_process_reuses_the_first_ones_programs(tmp_path):
    # results are identical with and without the cache: the first process compiles afresh
    # (and only writes the cache), the second runs the executables it loads from it, the third
    # has the cache turned off; the same expert data, tree and candidates (a BC run)
    env = {**os.environ, "GAILJAX_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("GAILJAX_NO_CACHE", None)
    first = _run(env)
    assert first["dir"] == str(tmp_path / "cache")
    assert first["entries_at_start"] == 0 and first["misses"] > 0 and first["entries"] > 0
    assert first["hits"] == 0
    second = _run(env)
    assert second["hits"] > 0 and second["misses"] == 0
    assert second["entries_at_start"] >= first["entries"]
    _same_results(first, second)  # the same programs, the same numbers
    off = _run({**env, "GAILJAX_NO_CACHE": "1"})
    assert off["dir"] is None and off["hits"] == 0
    _same_results(first, off)


@pytest.mark.slow
def test_a_gail_run_and_its_evaluation_are_identical_from_the_cache(tmp_path):
    env = {**os.environ, "GAILJAX_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("GAILJAX_NO_CACHE", None)
    fresh, cached = _run(env, "gail"), _run(env, "gail")
    assert fresh["hits"] == 0 and cached["hits"] > 0 and cached["misses"] == 0
    assert fresh["metrics"] and fresh["history"]
    _same_results(fresh, cached)


def test_a_cache_that_never_hits_is_reported(monkeypatch):
    monkeypatch.setitem(cache._state, "dir", cache.default_dir())
    monkeypatch.setitem(cache._state, "entries_at_start", 12)
    monkeypatch.setitem(cache._state, "hits", 0)
    monkeypatch.setitem(cache._state, "misses", 5)
    monkeypatch.setattr(cache, "_entries", lambda folder: 12)  # rewritten, none added
    message = cache.warning()
    assert message and "12 entries but none was reused" in message and "38445" in message
    monkeypatch.setitem(cache._state, "hits", 1)
    assert cache.warning() is None
    # a new workload: no hits, but its misses wrote new entries (nothing was rejected)
    monkeypatch.setitem(cache._state, "hits", 0)
    monkeypatch.setattr(cache, "_entries", lambda folder: 20)
    assert cache.warning() is None
