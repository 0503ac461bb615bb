"""The trained agent from Python: loading, deterministic actions, and success rates equal to
`playground evaluate` on the same seeds."""

import json
import shutil
import subprocess

import numpy as np
import pytest

import imagine_playground as ip


@pytest.fixture(scope="module")
def authors():
    return ip.Agent.from_authors()


def test_actions_are_deterministic_float32(authors):
    env = ip.PlaygroundEnv()
    obs, _ = env.reset(seed=0, options={"goal": "Grasp any cat"})
    a = authors.act(obs)
    assert a.shape == (3,) and a.dtype == np.float32
    assert np.array_equal(a, authors.act(obs["observation"], "Grasp any cat"))
    batch = authors.act(np.stack([obs["observation"]] * 5), "Grasp any cat")
    assert batch.shape == (5, 3)
    assert np.allclose(batch, a, atol=1e-6)
    assert authors.embed(["Go left", "Go right"]).shape == (2, 100)


def test_a_converted_checkpoint_acts_as_the_authors_agent(authors, playground_bin, tmp_path):
    subprocess.run(
        [playground_bin, "convert-authors", "--authors-checkpoint",
         ip.shared_file("data/authors_checkpoint"), "--out", str(tmp_path / "ck")],
        check=True, capture_output=True,
    )
    ours = ip.Agent.from_checkpoint(tmp_path / "ck")
    venv = ip.PlaygroundVectorEnv(16)
    obs, _ = venv.reset(seed=3)
    for _ in range(20):
        a = authors.act(obs)
        assert np.array_equal(a, ours.act(obs))
        obs, *_ = venv.step(a)


def cli_evaluate(playground_bin, tmp_path, seed, episodes):
    out = tmp_path / f"eval-{seed}.json"
    subprocess.run(
        [playground_bin, "evaluate", "--authors-checkpoint", ip.shared_file("data/authors_checkpoint"),
         "--train-episodes", str(episodes), "--test-episodes", str(episodes),
         "--seed", str(seed), "--quiet", "--json", str(out)],
        check=True, capture_output=True,
    )
    return json.loads(out.read_text())


@pytest.mark.parametrize("seed", [0, 17])
def test_success_rates_equal_playground_evaluate(authors, playground_bin, tmp_path, seed):
    cli = cli_evaluate(playground_bin, tmp_path, seed, 2)
    py = ip.evaluate(authors, episodes=2, seed=seed)
    assert py["episodes"] == cli["episodes"] == 2 * 255
    assert py["per_goal"] == cli["per_goal"]
    assert py["sr_train"] == pytest.approx(cli["sr_train"], abs=1e-12)
    assert py["sr_test"] == pytest.approx(cli["sr_test"], abs=1e-12)
    # The published agent solves most train goals (a check that the comparison is not 0 = 0).
    assert py["sr_train"] > 0.5


def test_a_runs_checkpoint_evaluates_as_playground_evaluate(playground_bin, run_checkpoint, tmp_path):
    agent = ip.Agent.from_checkpoint(run_checkpoint)
    out = tmp_path / "run-eval.json"
    # `playground evaluate --checkpoint` on a run's checkpoints reproduces its epoch row (the
    # run's seed and episode counts, no --seed); its networks alone, copied out of the run,
    # are evaluated on the scenes of any seed, as `ip.evaluate` runs them.
    nets = tmp_path / "nets"
    nets.mkdir()
    for name in ("actor.bpk", "encoder.bpk", "reward.bpk"):
        if (run_checkpoint / name).exists():
            shutil.copy(run_checkpoint / name, nets / name)
    subprocess.run(
        [playground_bin, "evaluate", "--checkpoint", str(nets), "--train-episodes", "2",
         "--test-episodes", "2", "--seed", "5", "--quiet", "--json", str(out)],
        check=True, capture_output=True,
    )
    cli = json.loads(out.read_text())
    py = ip.evaluate(agent, episodes=2, seed=5)
    assert py["per_goal"] == cli["per_goal"]
    assert py["sr_train"] == pytest.approx(cli["sr_train"], abs=1e-12)
    # A smoke run's agent is not the published one: its actions differ.
    env = ip.PlaygroundEnv()
    obs, _ = env.reset(seed=0, options={"goal": "Go left"})
    assert not np.array_equal(agent.act(obs), ip.Agent.from_authors().act(obs))
