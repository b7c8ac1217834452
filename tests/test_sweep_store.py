"""Sweep groundwork: the paper's grid, a store that survives kill -9, the tables' arithmetic."""

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from gailjax.sweep import GridRun, Store, comparison_table, mean_ci95, paper_grid, paper_table
from gailjax.sweep.tables import to_csv, to_markdown


def test_paper_grid_has_288_gail_runs_and_the_bc_baselines():
    grid = paper_grid()
    gail = [s for s in grid if s.algorithm == "gail"]
    bc = [s for s in grid if s.algorithm == "bc"]
    assert len(gail) == 3 * 3 * 16 * 2 == 288
    assert len(bc) == 3 * 3 * 2 * 3
    assert len({s.key for s in grid}) == len(grid)  # keys are unique
    assert len({s.options for s in gail}) == 16
    grid_run = gail[5]
    assert GridRun.from_dict(json.loads(grid_run.to_json())) == grid_run


def test_store_round_trip_dedup_and_torn_line(tmp_path):
    store = Store(tmp_path)
    store.append({"key": "a", "v": 1})
    store.append({"key": "b", "v": 2})
    store.append({"key": "a", "v": 3})  # a duplicate key: the first row wins
    with open(store.path, "ab") as f:
        f.write(b'{"key": "c", "v": ')  # a writer killed mid-line
    assert [r["v"] for r in store.rows()] == [1, 2]
    assert store.finished_keys() == {"a", "b"}
    store.append({"key": "c", "v": 4})  # the torn tail is cut off first
    assert [r["v"] for r in store.rows()] == [1, 2, 4]
    assert store.path.read_bytes().endswith(b"\n")
    with pytest.raises(ValueError, match="key"):
        store.append({"v": 5})


WRITER = textwrap.dedent(
    """
    import sys, time
    from gailjax.sweep import Store
    store = Store(sys.argv[1])
    done = store.finished_keys()
    for i in range(int(sys.argv[2])):
        key = f"run{i}"
        if key in done:
            continue
        store.append({"key": key, "payload": "x" * 5000, "i": i})
        time.sleep(0.002)
    print("finished", flush=True)
    """
)


def test_kill_9_mid_sweep_then_resume_loses_and_duplicates_nothing(tmp_path):
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path), "400"])
    store = Store(tmp_path)
    deadline = time.time() + 30
    while time.time() < deadline and len(store.rows()) < 40:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)  # a real signal to a real process, mid-sweep
    proc.wait()
    partial = store.rows()
    assert 40 <= len(partial) < 400
    run = subprocess.run(
        [sys.executable, str(script), str(tmp_path), "400"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0 and "finished" in run.stdout
    rows = store.rows()
    assert [r["i"] for r in rows] == list(range(400))  # nothing lost, nothing twice, in order
    assert all(r["payload"] == "x" * 5000 for r in rows)  # nothing corrupt
    lines = store.path.read_bytes().split(b"\n")
    assert lines[-1] == b"" and len(lines) - 1 == 400


def test_ci95_against_a_hand_computation():
    mean, half = mean_ci95([1.0, 2.0, 3.0, 4.0])
    # mean 2.5, s = sqrt(5/3) = 1.29099, t_{0.975, 3} = 3.18245
    assert mean == 2.5
    assert half == pytest.approx(3.182446 * 1.290994 / 2.0, rel=1e-5)
    assert math.isnan(mean_ci95([7.0])[1])
    with pytest.raises(ValueError, match="no values"):
        mean_ci95([])


def _row(algorithm, depth, run, options, reward, fidelity, replicate=0, selection=None):
    grid_run = GridRun(algorithm, "CartPole-v1", depth, run, options, replicate)
    metrics = {
        "reward": {"mean": reward, "std": 1.0},
        "fidelity_expert_states": fidelity,
        "n_expert_pairs": 500,
        "expert_reward": {"mean": 500.0, "std": 0.0},
        "training_expert_reward": {"mean": 480.0 + run, "std": 0.0, "n_episodes": 1},
        "selection_reward": reward if selection is None else selection,
    }
    return {"key": grid_run.key, "config": grid_run.to_dict(), "metrics": metrics}


def test_paper_table_sorts_by_gail_reward_then_fidelity_and_averages_bc():
    on, off = (True, False, False, False), (False, False, False, False)
    rows = [
        _row("gail", 1, 0, off, 100.0, 0.5),
        _row("gail", 1, 0, on, 300.0, 0.6),
        _row("gail", 2, 0, off, 300.0, 0.9),
        _row("bc", 1, 0, off, 10.0, 0.2, replicate=0),
        _row("bc", 1, 0, off, 20.0, 0.4, replicate=1),
    ]
    table = paper_table(rows, "CartPole-v1")
    assert [(r["L"], r["O"]) for r in table] == [(300.0, 0.9), (300.0, 0.6), (100.0, 0.5)]
    depth1 = [r for r in table if r["B"] == 1]
    assert all(r["J"] == 15.0 and r["N"] == pytest.approx(0.3) for r in depth1)
    assert table[1]["C"] is True and table[0]["C"] is False
    assert math.isnan(table[0]["J"])  # no BC baseline at depth 2
    # H, I: the run's training expert trajectory (as the paper), not the expert's evaluation
    assert all(r["H"] == 480.0 and r["I"] == 0.0 for r in table)
    md = to_markdown(table)
    assert md.splitlines()[0].startswith("| A | B | C |") and "TRUE" in md
    assert to_csv(table).splitlines()[0].startswith("A,B,C,D,E,F,G,H,I,J,K,L,M,N,O")


def test_comparison_table_intervals_and_gail_options_chosen_on_selection_episodes():
    off, on, own = (False,) * 4, (True,) * 4, (True, False, False, False)
    # "0000" has the best evaluation reward (what is reported), "1000" the best selection
    # reward: the table must choose 1000 and report 1000's evaluation numbers
    rows = [
        _row("gail", 1, r, off, v, 0.5, selection=0.0) for r, v in enumerate([7.0, 8.0, 9.0, 9.0])
    ]
    rows += [_row("gail", 1, r, on, v, 0.7, selection=1.0) for r, v in enumerate([2.0, 4.0])]
    rows += [_row("gail", 1, r, own, v, 0.9, selection=6.0) for r, v in enumerate([5.0, 1.0])]
    rows += [_row("dagger", 1, r, off, v, 0.8) for r, v in enumerate([7.0, 9.0])]
    table = comparison_table(rows)
    assert [e["algorithm"] for e in table] == [
        "expert",
        "gail (options chosen on selection episodes)",
        "gail (all options)",
        "dagger",
    ]
    best = table[1]
    assert best["options"] == "1000" and best["reward"] == 3.0 and best["fidelity"] == 0.9
    assert best["chosen_by"] == "selection episodes"
    assert best["reward_ci95"] == pytest.approx(mean_ci95([5.0, 1.0])[1])
    dagger = table[3]
    assert dagger["n"] == 2 and dagger["reward"] == 8.0
    assert dagger["reward_ci95"] == pytest.approx(12.706205 * math.sqrt(2.0) / math.sqrt(2.0))
    assert table[0]["reward"] == 500.0 and math.isnan(table[0]["fidelity"])
    assert table[0]["std"] == 0.0  # the expert's own spread
    assert np.isfinite(best["reward_ci95"])


def test_cli_sweep_grid_file_resume_and_tables(tmp_path, capsys):
    from gailjax import cli

    grid = tmp_path / "grid.toml"
    grid.write_text(
        'envs = ["MountainCar-v0"]\ndepths = [1]\nruns = [0]\noptions = [[false, false, false, false]]\n'
        'bc_replicates = 1\nothers = ["dagger"]\nn_eval_episodes = 5\n'
        "[gail]\nepochs = 2\ndisc_steps = 10\n"
    )
    out = tmp_path / "sweep"
    # in this process (--workers 1): worker processes are tested in test_sweep_runner.py, and
    # each would import and compile afresh
    argv = ["sweep", "--grid", str(grid), "--out", str(out), "--workers", "1"]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    assert "ran 3 runs" in captured.err and "## paper_MountainCar-v0" in captured.out
    assert "| dagger |" in captured.out  # the comparison table has the DAgger row
    assert cli.main(argv) == 0  # resume: nothing left
    assert "ran 0 runs" in capsys.readouterr().err
    assert len(Store(out).rows()) == 3
    # the same grid with other settings is refused before any work, as every row records what
    # made it besides its key (issue 34)
    grid.write_text(grid.read_text().replace("n_eval_episodes = 5", "n_eval_episodes = 6"))
    assert cli.main(argv) == 2
    assert "n_eval_episodes: 5 in the rows, 6 in this grid" in capsys.readouterr().err
    from gailjax.sweep.tasks import sweep_settings

    made = sweep_settings(5, {"epochs": 2, "disc_steps": 10})
    assert all(r["sweep_settings"] == made for r in Store(out).rows())
    assert cli.main(["tables", str(out)]) == 0
    csv_text = (out / "tables" / "paper_MountainCar-v0.csv").read_text()
    assert csv_text.splitlines()[0] == "A,B,C,D,E,F,G,H,I,J,K,L,M,N,O"
    assert (out / "tables" / "comparison.md").exists()


def test_grid_file_errors(tmp_path, capsys):
    from gailjax import cli
    from gailjax.sweep.config import grid_from_file

    bad = tmp_path / "bad.toml"
    bad.write_text('envs = ["Pong"]\n')
    with pytest.raises(ValueError, match="unknown environment 'Pong'"):
        grid_from_file(bad)
    bad.write_text('envs = ["Pendulum-v1"]\n')  # continuous: refused with the reason
    with pytest.raises(ValueError, match="Pendulum-v1 has continuous actions; the sweep runs"):
        grid_from_file(bad)
    bad.write_text("depht = [1]\n")
    with pytest.raises(ValueError, match="unknown keys \\['depht'\\]"):
        grid_from_file(bad)
    bad.write_text("[gail]\ndepth = 2\n")
    with pytest.raises(ValueError, match="cannot set \\['depth'\\]"):
        grid_from_file(bad)
    bad.write_text("[gail]\nepoch = 2\n")
    with pytest.raises(ValueError, match="\\[gail\\]"):
        grid_from_file(bad)
    assert cli.main(["tables", str(tmp_path / "empty")]) == 2
    assert "no finished runs" in capsys.readouterr().err


def test_grid_tables_reach_each_algorithms_config(tmp_path):
    """Issue 31, item 4: a grid's [dagger] (likewise [bc], [viper], [aggrevate]) table rides in
    its runs' grid_runs (and their rows) and reaches the algorithm's config; a field the config
    does not have is one line naming the table and the fields it has."""
    from gailjax.settings import BCConfig, DAggerConfig, VIPERConfig
    from gailjax.sweep.config import grid_from_file
    from gailjax.sweep.tasks import run_config

    grid = tmp_path / "grid.toml"
    grid.write_text(
        'envs = ["MountainCar-v0"]\ndepths = [2]\nruns = [0]\noptions = []\nbc_replicates = 1\n'
        'others = ["dagger", "viper"]\n[gail]\nccp_alpha = 0.01\n'
        "[dagger]\niterations = 2\n[bc]\nn_expert_episodes = 4\n"
    )
    grid_runs, settings = grid_from_file(grid)
    by_algorithm = {s.algorithm: s for s in grid_runs}
    dagger, bc, viper = by_algorithm["dagger"], by_algorithm["bc"], by_algorithm["viper"]
    assert dagger.settings == (("iterations", 2),)
    assert GridRun.from_dict(json.loads(dagger.to_json())) == dagger  # a row's config reads back
    config = run_config(dagger, settings["gail"])
    assert isinstance(config, DAggerConfig)
    assert (config.iterations, config.depth, config.ccp_alpha) == (2, 2, 0.01)
    assert run_config(bc, settings["gail"]) == BCConfig(
        depth=2, ccp_alpha=0.01, n_expert_episodes=4, pairing="state", random_state=0
    )
    assert run_config(viper, settings["gail"]) == VIPERConfig(depth=2, ccp_alpha=0.01)
    # a run with its table's settings is another run; one without keeps the key rows have
    assert dagger.key != GridRun("dagger", "MountainCar-v0", 2, 0).key
    assert viper.key == "viper/MountainCar-v0/d2/o0000/run0/r0"
    old_row = {k: v for k, v in viper.to_dict().items() if k != "settings"}
    assert GridRun.from_dict(old_row) == viper  # a row made before the tables
    grid.write_text("[dagger]\niteration = 2\n")
    with pytest.raises(
        ValueError,
        match=r"^grid: \[dagger\] in .*: unknown fields \['iteration'\]; known: .*iterations",
    ):
        grid_from_file(grid)
    grid.write_text("[viper]\ndepth = 2\n")
    with pytest.raises(ValueError, match=r"\[viper\] .*unknown fields \['depth'\]"):
        grid_from_file(grid)
    grid.write_text("[dagger]\niterations = 0\n")
    with pytest.raises(ValueError, match=r"^grid: \[dagger\] in .*iterations"):
        grid_from_file(grid)


# --- issue 34, 6: a resume with other settings is refused, never mixed ----------------------------


def _fake_run_task(task):
    """run_task's rows without the work: what the store and the tables read of them."""
    from gailjax import protocol

    return [
        {
            **_row(s.algorithm, s.depth, s.run, s.options, 10.0 + s.run, 0.5, s.replicate),
            "protocol": protocol.PROTOCOL_VERSION,
            "n_eval_episodes": task.n_eval_episodes,
            "sweep_settings": getattr(task, "settings", None),
        }
        for s in task.runs
    ]


def _grid(path, runs=(0,), n_eval_episodes=3, gail=""):
    path.write_text(
        f'envs = ["CartPole-v1"]\ndepths = [1]\nruns = {list(runs)}\noptions = []\n'
        f'bc_replicates = 0\nothers = ["dagger"]\nn_eval_episodes = {n_eval_episodes}\n'
        f"[gail]\n{gail}"
    )
    return path


def test_a_resume_with_other_settings_is_refused_naming_the_difference(
    tmp_path, capsys, monkeypatch
):
    from gailjax import cli
    from gailjax.sweep import tasks as runner

    monkeypatch.setattr(runner, "run_task", _fake_run_task)
    out = str(tmp_path / "sweep")
    grid = _grid(tmp_path / "grid.toml")
    assert cli.main(["sweep", "--grid", str(grid), "--out", out, "--workers", "1"]) == 0
    assert "ran 1 runs" in capsys.readouterr().err
    before = Store(out).path.read_bytes()
    _grid(grid, n_eval_episodes=6)
    assert cli.main(["sweep", "--grid", str(grid), "--out", out, "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "already finished" not in err and len(err.splitlines()) == 1
    assert "n_eval_episodes: 3 in the rows, 6 in this grid" in err and "new --out" in err
    _grid(grid, gail="disc_steps = 7\n")  # a [gail] setting changes the rows too
    assert cli.main(["sweep", "--grid", str(grid), "--out", out, "--workers", "1"]) == 2
    assert "[gail] disc_steps: 500 in the rows, 7 in this grid" in capsys.readouterr().err
    assert Store(out).path.read_bytes() == before  # nothing mixed in
    # spelling out a default is the same settings: the resume goes on as before
    _grid(grid, gail="disc_steps = 500\n")
    assert cli.main(["sweep", "--grid", str(grid), "--out", out, "--workers", "1"]) == 0
    assert "1 already finished" in capsys.readouterr().err
    # another grid with the same settings may share the folder, and its tables say so
    _grid(grid, runs=(1,))
    assert cli.main(["sweep", "--grid", str(grid), "--out", out, "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert "ran 1 runs" in err and "also hold 1 rows" in err and "not runs of this grid" in err


def test_rows_of_an_earlier_version_or_mixed_settings_are_refused(tmp_path, capsys, monkeypatch):
    from gailjax import cli, protocol
    from gailjax.sweep import tasks as runner
    from gailjax.sweep.runner import run_grid

    monkeypatch.setattr(runner, "run_task", _fake_run_task)
    old = Store(tmp_path / "old")
    grid_run = GridRun("dagger", "CartPole-v1", 1, 0)
    row = _row("dagger", 1, 0, (False,) * 4, 1.0, 0.5)
    old.append({**row, "protocol": protocol.PROTOCOL_VERSION})
    with pytest.raises(ValueError, match="do not record the settings they were made with"):
        run_grid([grid_run], old, n_eval_episodes=3, progress=False)
    assert cli.main(["tables", str(old.folder)]) == 0  # an old folder's tables still read
    capsys.readouterr()
    mixed = Store(tmp_path / "mixed")
    for run, episodes in ((0, 3), (1, 6)):
        row = _row("dagger", 1, run, (False,) * 4, 1.0, 0.5)
        mixed.append({**row, "protocol": protocol.PROTOCOL_VERSION,
                      "sweep_settings": runner.sweep_settings(episodes, {})})  # fmt: skip
    assert cli.main(["tables", str(mixed.folder)]) == 2
    err = capsys.readouterr().err
    assert "made with different settings (n_eval_episodes: 3 in 'dagger/" in err


def test_tables_of_a_row_without_config_is_a_one_line_error_naming_the_line(tmp_path, capsys):
    from gailjax import cli, protocol

    store = Store(tmp_path)
    good = {**_row("dagger", 1, 0, (False,) * 4, 1.0, 0.5), "protocol": protocol.PROTOCOL_VERSION}
    store.append(good)
    store.append({"key": "gail/x", "protocol": protocol.PROTOCOL_VERSION, "metrics": {}})
    assert cli.main(["tables", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"{store.path}:2: row 'gail/x' has no 'config'" in err and len(err.splitlines()) == 1
    broken = json.loads(json.dumps(good))
    del broken["metrics"]["reward"]["std"]
    store.path.write_text(json.dumps({**broken, "key": "k"}) + "\n")
    assert cli.main(["tables", str(tmp_path)]) == 2
    assert ":1: row 'k' has no metrics 'reward' with ['mean', 'std']" in capsys.readouterr().err


def test_tables_refuse_a_row_whose_env_would_name_a_path_or_markup(tmp_path, capsys):
    # a row's env names a table's file (paper_{env}.md) and fills its cells: a shared runs.jsonl
    # with "../../x" wrote outside tables/, and "<script>" went into the Markdown
    from gailjax import cli, protocol

    for env in ("../../outside", "<script>alert(1)</script>", 5):
        folder = tmp_path / f"case{len(list(tmp_path.iterdir()))}"
        store = Store(folder)
        row = {**_row("gail", 1, 0, (False,) * 4, 1.0, 0.5), "protocol": protocol.PROTOCOL_VERSION}
        row["config"]["env"] = env
        store.append(row)
        assert cli.main(["tables", str(folder)]) == 2
        err = capsys.readouterr().err
        assert f"{store.path}:1: row {row['key']!r} has no env of ['CartPole-v1'," in err
        assert not (folder / "tables").exists() and not (tmp_path / "outside.md").exists()


def test_ctrl_c_mid_sweep_says_how_many_runs_are_stored_and_exits_130(
    tmp_path, capsys, monkeypatch
):
    from gailjax import cli
    from gailjax.sweep import tasks as runner

    calls = []

    def interrupted_after_one(task):  # Ctrl-C while the second task runs
        calls.append(task)
        if len(calls) > 1:
            raise KeyboardInterrupt
        return _fake_run_task(task)

    monkeypatch.setattr(runner, "run_task", interrupted_after_one)
    grid = _grid(tmp_path / "grid.toml", runs=(0, 1))
    argv = ["sweep", "--grid", str(grid), "--out", str(tmp_path / "s"), "--workers", "1"]
    assert cli.main([*argv, "--sequential"]) == 130
    err = capsys.readouterr().err
    stored = f"gailjax sweep: interrupted; 1 of 2 runs stored in {Store(tmp_path / 's').path}, "
    assert stored + "run the same command to resume" in err and "Traceback" not in err
    monkeypatch.setattr(runner, "run_task", _fake_run_task)
    assert cli.main(argv) == 0  # the same command resumes
    assert "1 already finished" in capsys.readouterr().err
