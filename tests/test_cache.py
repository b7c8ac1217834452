"""The persistent compilation cache: a second process reuses what the first compiled, gives
the same numbers, and a cache that never hits is reported."""

import json
import os
import subprocess
import sys

from gailjax import cache

SCRIPT = """
import json
import jax
from gailjax import cache, policies, rollout
folder = cache.enable()
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # cache even quick ones
traj = rollout.rollout("CartPole-v1", policies.controller("CartPole-v1"), 0, 8)
print(json.dumps({**cache.stats(), "returns": [float(r) for r in traj.returns]}))
"""


def _run(env):
    run = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=300
    )
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_a_second_process_reuses_the_first_ones_programs(tmp_path):
    env = {**os.environ, "GAILJAX_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("GAILJAX_NO_CACHE", None)
    first = _run(env)
    assert first["dir"] == str(tmp_path / "cache")
    assert first["entries_at_start"] == 0 and first["misses"] > 0 and first["entries"] > 0
    second = _run(env)
    assert second["hits"] > 0 and second["entries_at_start"] >= first["entries"]
    assert second["returns"] == first["returns"]  # the same programs, the same numbers
    off = _run({**env, "GAILJAX_NO_CACHE": "1"})
    assert off["dir"] is None and off["hits"] == 0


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
