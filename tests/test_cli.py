"""The command line, end to end on a tiny budget."""

import json
import pickle
import subprocess
import sys

import numpy as np
import pytest

from gailjax import cli, trees


def test_extract_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    code = cli.main(
        [
            "extract",
            "--env",
            "MountainCar-v0",
            "--depth",
            "2",
            "--n-expert-episodes",
            "2",
            "--n-eval-episodes",
            "5",
            "--seed",
            "3",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    printed = capsys.readouterr().out
    assert "if car velocity <= " in printed and "fidelity, expert states" in printed
    results = json.loads((out / "results.json").read_text())
    assert results["env"] == "MountainCar-v0" and results["config"]["depth"] == 2
    assert results["config"]["seed"] == 3 and results["metrics"]["reward"]["n_episodes"] == 5
    assert 0.0 <= results["metrics"]["fidelity_expert_states"] <= 1.0
    assert results["versions"]["jax"] and results["versions"]["scikit-learn"]
    tree = pickle.loads((out / "tree.pkl").read_bytes())
    states = np.random.default_rng(0).normal(size=(500, 2)).astype(np.float32) * [0.5, 0.05]
    np.testing.assert_array_equal(tree.predict(states), trees.predict(tree, states))
    assert (out / "rules.txt").read_text().strip() == results["rules"]
    assert f"{results['metrics']['reward']['mean']:.2f}" in printed


@pytest.mark.parametrize(
    "argv, message",
    [
        (["extract", "--depth", "0"], "--depth: a tree needs depth >= 1"),
        (["extract", "--n-eval-episodes", "0"], "--n-eval-episodes: expected >= 1"),
    ],
)
def test_extract_bad_arguments(argv, message, capsys, tmp_path):
    assert cli.main([*argv, "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


def test_unknown_env_is_rejected_with_choices(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["extract", "--env", "Pong"])
    assert exit_info.value.code == 2
    assert "CartPole-v1" in capsys.readouterr().err


def test_help_is_complete(capsys):
    # the real entry point once, the rest in process (each subprocess pays a JAX import)
    run = subprocess.run(
        [sys.executable, "-m", "gailjax", "--help"], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    assert "usage: gailjax" in run.stdout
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
    argv = ["extract", "--expert", str(path), "--n-eval-episodes", "3", "--out", str(out)]
    assert cli.main(argv) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["expert"]["spec"] == str(path)


def test_extract_expert_errors(tmp_path, capsys):
    assert cli.main(["extract", "--expert", "model.pt", "--out", str(tmp_path)]) == 2
    assert "expected 'zoo', 'controller' or a .msgpack" in capsys.readouterr().err
    missing = tmp_path / "missing.msgpack"
    assert cli.main(["extract", "--expert", str(missing), "--out", str(tmp_path)]) == 2
    assert "no such file" in capsys.readouterr().err
    assert cli.main(["train-expert", "--out", str(tmp_path / "x.bin")]) == 2
    assert "--out: expert files end in .msgpack" in capsys.readouterr().err


def test_extract_gail_end_to_end(tmp_path, capsys):
    out = tmp_path / "gail"
    argv = [
        "extract",
        "--algo",
        "gail",
        "--all-options",
        "--epochs",
        "2",
        "--disc-steps",
        "10",
        "--selection-episodes",
        "4",
        "--n-eval-episodes",
        "4",
        "--depth",
        "2",
        "--out",
        str(out),
    ]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "selected tree" in printed
    results = json.loads((out / "results.json").read_text())
    config = results["config"]
    assert results["algorithm"] == "gail" and config["epochs"] == 2 and config["disc_steps"] == 10
    assert config["own_generator_trajectories"] and config["access_to_expert"]
    assert config["sample_with_cost"] and config["discriminate_with_cost"]
    assert config["n_expert_episodes"] == 1  # the paper's default for GAIL
    assert [c["label"] for c in results["candidates"]][0] == "start"
    assert len(results["history"]) >= 1 and "disc_loss_last" in results["history"][0]
    tree = pickle.loads((out / "tree.pkl").read_bytes())
    assert tree.max_depth == 2


def test_extract_gail_bad_option(tmp_path, capsys):
    assert cli.main(["extract", "--algo", "gail", "--epochs", "0", "--out", str(tmp_path)]) == 2
    assert "--epochs: expected >= 1" in capsys.readouterr().err


@pytest.mark.parametrize("algo", ["dagger", "viper", "aggrevate"])
def test_extract_dagger_family_end_to_end(algo, tmp_path, capsys):
    out = tmp_path / algo
    argv = [
        "extract",
        "--algo",
        algo,
        "--iterations",
        "2",
        "--episodes-per-iteration",
        "1",
        "--n-rollins",
        "16",
        "--sample-budget",
        "500",
        "--selection-episodes",
        "3",
        "--n-eval-episodes",
        "3",
        "--depth",
        "2",
        "--out",
        str(out),
    ]
    assert cli.main(argv) == 0
    assert "selected tree" in capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    assert results["algorithm"] == algo and results["config"]["iterations"] == 2
    assert len(results["candidates"]) == 2
