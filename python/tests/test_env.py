"""The single environment: gymnasium's checker, the observation, the reward rule, episodes."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import imagine_playground as ip


def test_gymnasium_env_checker_passes_without_warnings():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(ip.PlaygroundEnv(), skip_render_check=True)
        check_env(gym.make(ip.ENV_ID).unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []


def test_make_by_id_gives_the_playground():
    env = gym.make(ip.ENV_ID, goals="test")
    assert isinstance(env.unwrapped, ip.PlaygroundEnv)
    _, info = env.reset(seed=3)
    assert info["goal"] in ip.goal_set("test")


def test_spaces_and_observation_layout():
    env = ip.PlaygroundEnv()
    assert env.action_space == gym.spaces.Box(-1, 1, (3,), np.float32)
    obs, info = env.reset(seed=0, options={"goal": "Grasp any cat"})
    assert obs["observation"].shape == (240,) and obs["observation"].dtype == np.float32
    assert obs["goal"].tolist() == ip.encode_tokens("Grasp any cat")
    assert ip.decode_tokens(obs["goal"].tolist()) == "Grasp any cat"
    # o_0 - o_0 = 0, the agent at the centre, gripper open, a cat first (the partner's scene).
    assert np.all(obs["observation"][120:] == 0)
    assert obs["observation"][:3].tolist() == [0.0, 0.0, -1.0]
    assert env.scene()[0]["type"] == "cat"
    assert sorted(set(obs["observation"][3:35].tolist())) == [0.0, 1.0]
    assert obs["observation"][3:35].sum() == 1.0, "object 0's type is one-hot"
    assert np.array_equal(obs["observation"][:120], env.world_observation().astype(np.float32))


def test_episode_is_50_steps_and_ends_with_descriptions():
    env = ip.PlaygroundEnv()
    env.reset(seed=1, options={"goal": "Go left"})
    for t in range(50):
        obs, reward, terminated, truncated, info = env.step(np.array([-1, 0, -1], np.float32))
        assert not terminated
        assert truncated == (t == 49)
    # Walking left for 50 steps reaches the left wall: the goal holds, the partner says so.
    assert reward == 1.0 and info["is_success"]
    assert "Go left" in info["descriptions"]["train"]
    assert set(info["descriptions"]) == {"train", "test", "extra"}
    assert obs["observation"][0] == np.float32(-1.2)


def test_reward_is_whether_the_goal_holds_now():
    env = ip.PlaygroundEnv()
    env.reset(seed=2, options={"goal": "Go right"})
    rewards = []
    for t in range(50):
        a = [1, 0, -1] if t < 20 else [-1, 0, -1]
        _, r, _, _, _ = env.step(np.array(a, np.float32))
        rewards.append(r)
        assert r == (1.0 if "Go right" in env.descriptions()["train"] else 0.0)
    assert 1.0 in rewards and rewards[-1] == 0.0, "reached the right, then left it"


def test_scene_follows_the_social_partner_for_the_goal():
    env = ip.PlaygroundEnv()
    for seed in range(20):
        env.reset(seed=seed, options={"goal": "Grow any plant"})
        scene = env.scene()
        assert scene[1]["type"] == "water", scene  # a plant to grow gets water beside it
        plants = ["algae", "bonsai", "bush", "cactus", "carnivorous", "flower", "grass", "rose", "tea", "tree"]
        assert scene[0]["type"] in plants


def test_goals_are_drawn_from_the_goal_set():
    env = ip.PlaygroundEnv(goals=["Go left", "Go right"])
    seen = {env.reset(seed=s)[1]["goal"] for s in range(30)}
    assert seen == {"Go left", "Go right"}
    env = ip.PlaygroundEnv(goals="test")
    assert {env.reset(seed=s)[1]["goal"] for s in range(10)} <= set(ip.goal_set("test"))


def test_goal_sets_by_generalisation_type():
    assert len(ip.goal_set("train")) == 191
    assert len(ip.goal_set("test")) == 64
    assert len(ip.goal_set("extra")) == 59
    counts = [len(ip.goal_set("test", t)) for t in range(1, 6)]
    assert counts == [4, 8, 4, 4, 44]
    assert sorted(sum((ip.goal_set("test", t) for t in range(1, 6)), [])) == ip.goal_set("test")
    assert ip.goal_split("Grasp any animal") == ("test", 3)
    assert ip.goal_split("Go left") == ("train", None)
    assert ip.goal_split("Grasp any unicorn") == (None, None)


def test_imagined_goals_equal_the_cli(playground_bin):
    import json
    import subprocess

    for seed, method in [(0, "cgh"), (4, "low_coverage")]:
        out = subprocess.run(
            [playground_bin, "imagine", "--seed", str(seed), "--variant", method, "--json"],
            check=True, capture_output=True, text=True,
        ).stdout
        cli = json.loads(out)
        g = ip.GoalGenerator(seed=seed, method=method)
        imagined = g.imagine(ip.goal_set("train"))
        assert imagined == [x["goal"] for x in cli["imagined"]]
        assert ip.coverage_precision(imagined) == pytest.approx((cli["coverage"], cli["precision"]), abs=0)
        assert len(imagined) > 50


def test_final_reward_mode_judges_only_the_last_step():
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (50, 3)).astype(np.float32)
    actions[:, 0] = -1  # heads left: "Go left" holds from some step on
    runs = {}
    for mode in ("step", "final"):
        env = ip.PlaygroundEnv(reward=mode)
        env.reset(seed=4, options={"goal": "Go left"})
        runs[mode] = [env.step(a) for a in actions]
    step_rewards = [r[1] for r in runs["step"]]
    final_rewards = [r[1] for r in runs["final"]]
    assert step_rewards.count(1.0) > 5
    assert final_rewards[:-1] == [0.0] * 49 and final_rewards[-1] == step_rewards[-1] == 1.0
    for a, b in zip(runs["step"], runs["final"]):
        assert np.array_equal(a[0]["observation"], b[0]["observation"])
    assert runs["final"][-1][4]["descriptions"] == runs["step"][-1][4]["descriptions"]
    with pytest.raises(ValueError, match='reward "dense"'):
        ip.PlaygroundEnv(reward="dense")
