"""Every bad input raises an exception that names the problem; the interpreter never crashes."""

import subprocess
import sys

import numpy as np
import pytest

import imagine_playground as ip


@pytest.fixture
def env():
    e = ip.PlaygroundEnv()
    e.reset(seed=0)
    return e


def test_unknown_goal_word(env):
    with pytest.raises(ip.GoalError, match="unicorn"):
        env.reset(options={"goal": "Grasp any unicorn"})
    with pytest.raises(ip.GoalError, match="at most 4"):
        env.reset(options={"goal": "Grasp any red cat now"})
    with pytest.raises(ip.GoalError, match="1 to 4 words"):
        env.reset(options={"goal": ""})
    with pytest.raises(ip.GoalError, match="unicorn"):
        ip.PlaygroundEnv(goals=["Go left", "Grow a unicorn"])
    with pytest.raises(ip.GoalError, match="goal set"):
        ip.PlaygroundEnv(goals="validation")
    with pytest.raises(ip.GoalError, match="unicorn"):
        ip.PlaygroundVectorEnv(2).reset(options={"goals": ["Go left", "Grasp any unicorn"]})
    assert issubclass(ip.GoalError, ValueError)


def test_imagined_nonsense_of_known_words_is_a_goal_never_rewarded(env):
    env.reset(seed=0, options={"goal": "Grow any chair"})
    for _ in range(50):
        _, r, _, _, _ = env.step(env.action_space.sample())
        assert r == 0.0


def test_wrong_action_shape_or_dtype(env):
    with pytest.raises(ip.ActionError, match=r"shape \(3,\), got \(2,\)"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(ip.ActionError, match=r"got \(1, 3\)"):
        env.step(np.zeros((1, 3), np.float32))
    with pytest.raises(ip.ActionError, match="dtype float32.*int64"):
        env.step(np.zeros(3, np.int64))
    with pytest.raises(ip.ActionError, match="dtype"):
        env.step(np.array(["a", "b", "c"]))
    venv = ip.PlaygroundVectorEnv(4)
    venv.reset(seed=0)
    with pytest.raises(ip.ActionError, match=r"shape \(4, 3\), got \(3, 3\)"):
        venv.step(np.zeros((3, 3), np.float32))
    assert issubclass(ip.ActionError, ValueError)


def test_nan_action(env):
    with pytest.raises(ip.ActionError, match=r"action\[1\] is NaN"):
        env.step(np.array([0.0, np.nan, 0.0], np.float32))
    with pytest.raises(ip.ActionError, match=r"action\[2\] is inf"):
        env.step(np.array([0.0, 0.0, np.inf]))
    venv = ip.PlaygroundVectorEnv(4)
    venv.reset(seed=0)
    a = np.zeros((4, 3), np.float32)
    a[2, 0] = np.nan
    with pytest.raises(ip.ActionError, match=r"actions\[2, 0\] is NaN"):
        venv.step(a)
    # A refused action changed nothing: the episode goes on from where it was.
    assert env._worlds.steps(0) == 0


def test_step_after_the_episode_ended(env):
    for _ in range(50):
        env.step(np.zeros(3, np.float32))
    with pytest.raises(ip.EpisodeOverError, match="ended"):
        env.step(np.zeros(3, np.float32))
    env.reset()
    env.step(np.zeros(3, np.float32))


def test_step_before_reset():
    with pytest.raises(ip.EpisodeOverError, match="reset"):
        ip.PlaygroundEnv().step(np.zeros(3, np.float32))
    with pytest.raises(ip.EpisodeOverError, match="reset"):
        ip.PlaygroundVectorEnv(2).step(np.zeros((2, 3), np.float32))


def test_bad_scene_and_options(env):
    scene = env.scene()
    bad = [dict(o) for o in scene]
    bad[1]["type"] = "unicorn"
    with pytest.raises(ip.SceneError, match=r"objects\[1\]\.type"):
        env.reset(options={"scene": bad})
    with pytest.raises(ip.SceneError, match=r"expected 3 objects"):
        env.reset(options={"scene": scene[:2]})
    bad = [dict(o) for o in scene]
    bad[0]["rgb"] = [5.0, 5.0, 5.0]
    with pytest.raises(ip.SceneError, match="colour box"):
        env.reset(options={"scene": bad})
    with pytest.raises(ValueError, match="'goals'"):
        env.reset(options={"goals": ["Go left"]})
    with pytest.raises(ValueError, match="one per world"):
        ip.PlaygroundVectorEnv(3).reset(options={"goals": ["Go left"]})


def test_bad_checkpoint(tmp_path):
    with pytest.raises(ip.CheckpointError, match="actor.bpk"):
        ip.Agent.from_checkpoint(tmp_path)
    with pytest.raises(ip.CheckpointError):
        ip.Agent.from_authors(tmp_path)


def test_bad_agent_input():
    agent = ip.Agent.from_authors()
    with pytest.raises(ip.GoalError, match="unicorn"):
        agent.act(np.zeros(240, np.float32), "Grasp any unicorn")
    with pytest.raises(ValueError, match=r"\(n, 240\)"):
        agent.act(np.zeros((2, 120), np.float32), "Go left")
    with pytest.raises(ValueError, match="one goal per state"):
        agent.act(np.zeros((2, 240), np.float32), ["Go left"] * 3)


def test_no_bad_input_crashes_the_interpreter():
    # The same misuse in a fresh interpreter: every one is a Python exception, and the process
    # then exits normally (a Rust panic or abort would end it with a signal or status 101/134).
    code = """
import numpy as np, imagine_playground as ip
env = ip.PlaygroundEnv(); env.reset(seed=0)
caught = 0
for bad in (lambda: env.step(np.full(3, np.nan)), lambda: env.step(np.zeros(7)),
            lambda: env.reset(options={"goal": "Fly away"}), lambda: env.step("left"),
            lambda: env._worlds.descriptions(5), lambda: ip.decode_tokens([99])):
    try:
        bad()
    except Exception as e:
        caught += 1
print(caught)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "6"
