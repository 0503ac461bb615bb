"""The native vector environment: its spaces, and step by step the same as gymnasium's
SyncVectorEnv over the single environment (seeds, rewards, next-step autoreset, descriptions)."""

import gymnasium as gym
import numpy as np
import pytest

import imagine_playground as ip


def test_spaces_are_the_single_spaces_batched():
    env = ip.PlaygroundVectorEnv(8)
    assert env.observation_space == gym.vector.utils.batch_space(env.single_observation_space, 8)
    assert env.action_space.shape == (8, 3) and env.action_space.dtype == np.float32
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space
    obs, *_ = env.step(env.action_space.sample())
    assert obs in env.observation_space
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP


def test_make_vec_by_id():
    env = gym.make_vec(ip.ENV_ID, num_envs=4)
    assert isinstance(env.unwrapped, ip.PlaygroundVectorEnv) and env.num_envs == 4
    obs, _ = env.reset(seed=5)
    assert obs["observation"].shape == (4, 240)


def test_same_as_sync_vector_env_of_single_envs_over_three_episodes():
    n, steps = 5, 160  # three episodes and the autoresets between them
    ours = ip.PlaygroundVectorEnv(n, goals="train")
    ref = gym.vector.SyncVectorEnv(
        [lambda: ip.PlaygroundEnv(goals="train") for _ in range(n)],
        autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP,
    )
    rng = np.random.default_rng(7)
    o1, i1 = ours.reset(seed=11)
    o2, i2 = ref.reset(seed=11)
    assert list(i1["goal"]) == list(i2["goal"])
    ended = 0
    for t in range(steps):
        # Wide actions, some outside [-1, 1] (the world clips them).
        a = rng.uniform(-1.3, 1.3, (n, 3)).astype(np.float32)
        for x, y in ((o1, o2),):
            assert np.array_equal(x["observation"], y["observation"]), t
            assert np.array_equal(x["goal"], y["goal"]), t
        o1, r1, te1, tr1, i1 = ours.step(a)
        o2, r2, te2, tr2, i2 = ref.step(a)
        assert np.array_equal(r1, r2) and np.array_equal(te1, te2) and np.array_equal(tr1, tr2), t
        if tr1.any():
            ended += int(tr1.sum())
            for key in ("descriptions", "is_success"):
                assert np.array_equal(i1[f"_{key}"], i2[f"_{key}"]), (t, key)
            assert np.array_equal(i1["is_success"], i2["is_success"])
            for split in ("train", "test", "extra"):
                assert list(i1["descriptions"][split]) == list(i2["descriptions"][split]), t
                assert np.array_equal(i1["descriptions"][f"_{split}"], tr1)
            assert np.array_equal(i1["_descriptions"], tr1)
    assert ended == 3 * n
    assert np.array_equal(o1["observation"], o2["observation"])


def test_rewards_follow_the_goal_in_every_world():
    env = ip.PlaygroundVectorEnv(3, goals=["Go left"])
    env.reset(seed=0, options={"goals": ["Go left", "Go right", "Go top"]})
    a = np.tile(np.array([[-1, 0, -1]], np.float32), (3, 1))
    for _ in range(50):
        _, r, _, tr, info = env.step(a)
    assert r.tolist() == [1.0, 0.0, 0.0] and tr.all()
    assert "Go left" in info["descriptions"]["train"][0]
    assert info["is_success"].tolist() == [True, False, False]
    # The next step starts new episodes (goals from the set), ignoring the actions.
    obs, r, _, tr, info = env.step(-a)
    assert r.tolist() == [0.0, 0.0, 0.0] and not tr.any()
    assert list(info["goal"]) == ["Go left"] * 3
    assert np.all(obs["observation"][:, 120:] == 0)


def test_sixty_four_worlds_step_and_reset():
    env = ip.PlaygroundVectorEnv(64)
    obs, _ = env.reset(seed=123)
    assert obs["observation"].shape == (64, 240)
    seen = set()
    for _ in range(101):
        obs, r, te, tr, info = env.step(env.action_space.sample() * 1.5)
        seen |= set(r.tolist())
        assert obs in env.observation_space
    assert seen <= {0.0, 1.0}


def test_seeds_per_world_as_a_list():
    a = ip.PlaygroundVectorEnv(3)
    oa, _ = a.reset(seed=[5, 6, 7])
    b = ip.PlaygroundVectorEnv(3)
    ob, _ = b.reset(seed=5)  # world i gets 5 + i
    assert np.array_equal(oa["observation"], ob["observation"])
    with pytest.raises(ValueError, match="one per world"):
        a.reset(seed=[1, 2])
