"""The command line on a tiny budget (every --algo end to end: tests/test_protocol.py)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gailjax import cli
from gailjax.errors import GailjaxError


@pytest.mark.parametrize(
    "argv, message",
    [
        (["extract", "--depth", "0"], "--depth: a tree needs depth >= 1"),
        (["extract", "--n-eval-episodes", "0"], "--n-eval-episodes: expected an integer >= 1"),
    ],
)
def test_extract_bad_arguments(argv, message, capsys, tmp_path):
    assert cli.main([*argv, "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


def test_unknown_env_is_rejected_with_choices(capsys, tmp_path):
    assert cli.main(["extract", "--env", "Pong", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "error: env: unknown environment 'Pong'; known: CartPole-v1" in err
    assert "any gymnax id" in err and not (tmp_path / "run").exists()


def test_help_is_complete(capsys):
    # the real entry point once, the rest in process (each subprocess pays a JAX import)
    run = subprocess.run(
        [sys.executable, "-m", "gailjax", "--help"], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    assert "usage: gailjax" in run.stdout
    # an error through the real entry point: its code and its message survive the fast exit
    run = subprocess.run(
        [sys.executable, "-m", "gailjax", "extract", "--depth", "0"],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 2
    assert "--depth: a tree needs depth >= 1" in run.stderr
    expected = {
        "extract": ("--env", "--depth", "--seed", "--out", "--ccp-alpha", "--pairing"),
        "envs": (),
        "train-expert": ("--env", "--out"),
        "sweep": ("--preset", "--grid", "--workers", "--group-size", "--sequential"),
        "tables": (),
    }
    for command, flags in expected.items():
        with pytest.raises(SystemExit) as exit_info:
            cli.main([command, "--help"])
        assert exit_info.value.code == 0
        out = capsys.readouterr().out
        assert f"usage: gailjax {command}" in out
        for flag in flags:
            assert flag in out, (command, flag)


def test_help_imports_neither_jax_nor_scikit_learn_nor_gymnax():
    # gailjax.settings holds what the parser needs; `import gailjax` loads names on first use
    script = (
        "import sys, contextlib, io\n"
        "from gailjax import cli\n"
        "for argv in (['--help'], ['extract', '--help'], ['sweep', '--help']):\n"
        "    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "        cli.main(argv)\n"
        "heavy = [m for m in ('jax', 'sklearn', 'gymnax', 'flax', 'optax') if m in sys.modules]\n"
        "print(heavy)\n"
        "import gailjax\n"
        "print(gailjax.GAILConfig is gailjax.algorithms.GAILConfig, 'jax' in sys.modules)\n"
    )
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split("\n")[:2] == ["[]", "True True"]


def test_the_command_exits_without_teardown_only_when_nothing_is_left(monkeypatch):
    # gailjax.cli.console: the exit handlers run, then os._exit with main's code; a usage
    # error's code passes through; a live non-daemon thread gets the usual exit instead
    import threading

    calls = []
    monkeypatch.setattr(cli.atexit, "_run_exitfuncs", lambda: calls.append("atexit"))
    monkeypatch.setattr(cli.os, "_exit", lambda code: calls.append(("_exit", code)))
    for code, expected in ((0, 0), (2, 2), (None, 0)):
        monkeypatch.setattr(cli, "main", lambda code=code: code)
        calls.clear()
        cli.console()
        assert calls == ["atexit", ("_exit", expected)]

    def usage_error():
        raise SystemExit(2)

    monkeypatch.setattr(cli, "main", usage_error)
    calls.clear()
    cli.console()
    assert calls == ["atexit", ("_exit", 2)]

    class Full:  # a stream whose last flush fails (a full disk): the exit says so
        def flush(self):
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(cli, "main", lambda: 0)
    monkeypatch.setattr(cli.sys, "stdout", Full())
    calls.clear()
    cli.console()
    assert calls == ["atexit", ("_exit", 120)]
    monkeypatch.undo()
    monkeypatch.setattr(cli.atexit, "_run_exitfuncs", lambda: calls.append("atexit"))
    monkeypatch.setattr(cli.os, "_exit", lambda code: calls.append(("_exit", code)))

    release = threading.Event()
    worker = threading.Thread(target=release.wait)
    worker.start()
    try:
        monkeypatch.setattr(cli, "main", lambda: 3)
        calls.clear()
        with pytest.raises(SystemExit) as exit_info:
            cli.console()
        assert exit_info.value.code == 3 and calls == []
    finally:
        release.set()
        worker.join()


def test_envs_lists_names(capsys):
    assert cli.main(["envs"]) == 0
    text = capsys.readouterr().out
    assert "pole angular velocity" in text and "Acrobot-v1" in text


def test_train_expert_then_extract_from_it(tmp_path, capsys):
    path = tmp_path / "cartpole.msgpack"
    argv = ["train-expert", "--env", "CartPole-v1", "--seed", "1", "--total-steps", "4096"]
    assert cli.main([*argv, "--out", str(path)]) == 0
    assert path.exists() and path.with_suffix(".json").exists()
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["training"]["seed"] == 1 and meta["training"]["config"]["total_steps"] == 4096
    assert "trained in" in capsys.readouterr().out
    out = tmp_path / "run"
    argv = ["extract", "--algo", "bc", "--expert", str(path), "--n-eval-episodes", "3"]
    argv += ["--out", str(out)]
    assert cli.main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["expert"]["spec"] == str(path)


def test_a_report_finds_a_relative_expert_from_any_folder_and_refuses_a_changed_one(
    tmp_path, monkeypatch
):
    import shutil

    import jax

    from gailjax import envs, job
    from gailjax.experts import zoo
    from gailjax.metrics import policy_actions

    (tmp_path / "experts").mkdir()
    shipped = Path(zoo.__file__).parent / "zoo" / "CartPole-v1.msgpack"
    shutil.copy(shipped, tmp_path / "experts" / "mine.msgpack")
    shutil.copy(shipped.with_suffix(".json"), tmp_path / "experts" / "mine.json")
    monkeypatch.chdir(tmp_path)
    result = job.extract(
        "CartPole-v1", "experts/mine.msgpack", algorithm="bc", depth=1, n_eval_episodes=2
    )
    results = json.loads(json.dumps(result.to_dict()))
    assert results["expert"]["spec"] == "experts/mine.msgpack"
    assert results["expert"]["files"]["expert"]["path"] == str(
        tmp_path / "experts" / "mine.msgpack"
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the relative spec names nothing from here
    env = envs.make("CartPole-v1")
    again = job.expert_of(results, env)
    states = jax.random.normal(jax.random.PRNGKey(0), (64, 4)) * 0.1
    key = jax.random.PRNGKey(1)
    assert np.array_equal(
        policy_actions(again, states, key), policy_actions(result.expert, states, key)
    )
    blob = bytearray((tmp_path / "experts" / "mine.msgpack").read_bytes())
    blob[-1] ^= 1  # the same path, other contents
    (tmp_path / "experts" / "mine.msgpack").write_bytes(bytes(blob))
    with pytest.raises(GailjaxError, match="changed since this run was extracted"):
        job.expert_of(results, env)


def test_a_changed_expert_message_says_nothing_of_the_file_now_there(tmp_path, monkeypatch):
    # a shared results.json may name any file as its expert's record; the refusal printed a
    # hash prefix of whatever is there now (an oracle on the reader's files)
    import hashlib

    from gailjax import envs, job

    secret = tmp_path / "secret.txt"
    secret.write_bytes(b"the reader's own file")
    digest = hashlib.sha256(secret.read_bytes()).hexdigest()
    monkeypatch.chdir(tmp_path)
    results = {
        "expert": {
            "spec": "gone/expert.msgpack",  # not here: the recorded path is looked up instead
            "files": {"expert": {"path": str(secret), "sha256": "ab" * 32}},
        }
    }
    with pytest.raises(GailjaxError, match="changed since this run was extracted") as raised:
        job.expert_of(results, envs.make("CartPole-v1"))
    message = str(raised.value)
    assert "\n" not in message and "abababababab" in message  # the record's own hash only
    assert not any(digest[i : i + 8] in message for i in range(len(digest) - 7))


def test_extract_expert_errors(tmp_path, capsys):
    assert cli.main(["extract", "--expert", "model.pt", "--out", str(tmp_path)]) == 2
    assert "expected 'zoo', 'controller' or a .msgpack" in capsys.readouterr().err
    missing = tmp_path / "missing.msgpack"
    assert cli.main(["extract", "--expert", str(missing), "--out", str(tmp_path)]) == 2
    assert "no such file" in capsys.readouterr().err
    assert cli.main(["train-expert", "--out", str(tmp_path / "x.bin")]) == 2
    assert "--out: expert files end in .msgpack" in capsys.readouterr().err


def test_extract_gail_bad_option(tmp_path, capsys):
    assert cli.main(["extract", "--algo", "gail", "--epochs", "0", "--out", str(tmp_path)]) == 2
    assert "--epochs: expected an integer >= 1" in capsys.readouterr().err


def test_extract_refine_makes_the_refined_tree_the_folders_tree(tmp_path, monkeypatch, capsys):
    """`--refine` used to write refined_tree.json beside the extracted tree, while tree.json,
    and so report, export and to_gymnasium_policy, kept the unrefined one (issue 33, item 5).
    The refinement here is a stand-in (another tree, a marked record): only the folder's
    bookkeeping is under test, and the extract shares the earlier CLI tests' programs."""
    import dataclasses

    import gailjax as gj
    from gailjax import job, refinement, trees

    made = {}

    def stand_in(env, extraction, expert, **kwargs):
        data = extraction.expert_data
        other = trees.fit(data.states, data.actions, max_depth=1, ccp_alpha=0.0)
        evaluated = made["result"].evaluated
        after = dataclasses.replace(evaluated.record, fidelity_own_states=0.123)
        made["refined"] = other
        return refinement.Refined(
            tree=other,
            arrays=trees.compile_tree(other),
            before=evaluated.record,
            after=after,
            selected="a stand-in",
            selection_returns={},
            history=(),
            config={},
            evaluated=evaluated._replace(record=after),
            action_space=extraction.action_space,
        )

    real_extract = job.extract

    def remember(*args, **kwargs):
        made["result"] = real_extract(*args, **kwargs)
        return made["result"]

    monkeypatch.setattr(job, "extract", remember)
    monkeypatch.setattr(refinement, "refine", stand_in)
    out = tmp_path / "run"
    argv = ["extract", "--algo", "bc", "--n-eval-episodes", "3", "--refine"]
    assert cli.main([*argv, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "unrefined_tree.json" in printed
    results = json.loads((out / "results.json").read_text())
    # the default pruning, chosen on selection episodes: recorded and printed (issue 33, item 1)
    assert results["config"]["ccp_alpha"] == "auto"
    assert f"ccp_alpha auto -> {results['config']['ccp_alpha_chosen']:.4g}" in printed
    assert results["metrics"]["fidelity_own_states"] == 0.123  # the refined tree's record
    assert results["refinement"]["before"]["fidelity_own_states"] != 0.123
    tree_json = json.loads((out / "tree.json").read_text())
    assert tree_json == trees.tree_to_json(made["refined"])
    unrefined = json.loads((out / "unrefined_tree.json").read_text())
    assert unrefined == trees.tree_to_json(made["result"].extraction.tree) != tree_json
    assert (out / "rules.txt").read_text() != (out / "unrefined_rules.txt").read_text()
    policy = gj.to_gymnasium_policy(out)  # what a user replays is the refined tree
    states = made["result"].extraction.expert_data.states[:200]
    np.testing.assert_array_equal(
        [policy(s) for s in states], trees.predict(made["refined"], states)
    )
    # the report shows both trees, before and after (issue 33, item 5)
    assert cli.main(["report", str(out)]) == 0
    report = (out / "report" / "report.md").read_text()
    assert "## Before and after refinement" in report and "## Rules before refinement" in report
    before_after = report.split("## Before and after refinement")[1].split("## Rules before")[0]
    assert "| fidelity on the tree's own states (fraction) |" in before_after
    assert "| 0.123 |" in before_after  # the stand-in's "after"
    unrefined_rules = (out / "unrefined_rules.txt").read_text().strip().splitlines()[0]
    assert unrefined_rules in report.split("## Rules before refinement")[1]
