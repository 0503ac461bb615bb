"""Same seed, same episode: observations, rewards and descriptions, twice in one process and
across two processes; another seed, another episode."""

import hashlib
import json
import subprocess
import sys

import numpy as np

import imagine_playground as ip



def trajectory(seed: int) -> dict:
    """Two episodes of the single env and two of a 4-world vector env from `seed`, with actions
    from a numpy generator of the same seed: a digest of every observation and the rewards and
    descriptions in full."""
    h = hashlib.sha256()
    rewards, descriptions, goals = [], [], []
    env = ip.PlaygroundEnv()
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    goals.append(info["goal"])
    for t in range(100):
        if t == 50:
            obs, info = env.reset()
            goals.append(info["goal"])
        h.update(obs["observation"].tobytes())
        h.update(obs["goal"].tobytes())
        obs, r, _, tr, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        rewards.append(r)
        if tr:
            descriptions.append(info["descriptions"])
    venv = ip.PlaygroundVectorEnv(4)
    obs, info = venv.reset(seed=seed)
    goals += list(info["goal"])
    for _ in range(101):
        h.update(obs["observation"].tobytes())
        obs, r, _, tr, info = venv.step(rng.uniform(-1, 1, (4, 3)).astype(np.float32))
        rewards += r.tolist()
        if tr.any():
            d = info["descriptions"]
            descriptions += [{k: d[k][i] for k in ("train", "test", "extra")} for i in np.flatnonzero(tr)]
    return {"digest": h.hexdigest(), "rewards": rewards, "descriptions": descriptions, "goals": goals}


def test_same_seed_same_episode_in_one_process():
    a, b = trajectory(42), trajectory(42)
    assert a == b
    assert len(a["descriptions"]) == 2 + 8
    assert any(d["train"] for d in a["descriptions"]), "the episodes are described"


def test_same_seed_same_episode_across_processes():
    code = (
        "import json, sys\n"
        "sys.path.insert(0, sys.argv[2])\n"
        "from test_seeding import trajectory\n"
        "print(json.dumps(trajectory(int(sys.argv[1]))))\n"
    )
    here = str(__import__("pathlib").Path(__file__).parent)
    runs = [
        json.loads(
            subprocess.run(
                [sys.executable, "-c", code, "42", here], check=True, capture_output=True, text=True
            ).stdout
        )
        for _ in range(2)
    ]
    mine = json.loads(json.dumps(trajectory(42)))
    assert runs[0] == runs[1] == mine


def test_another_seed_gives_another_episode():
    a, b = trajectory(42), trajectory(43)
    assert a["digest"] != b["digest"]
    assert a["goals"] != b["goals"]


def test_a_seeded_reset_with_a_goal_is_the_actors_scene():
    # reset(seed, goal) organises the scene from Rng(seed) alone: the goal draw does not touch
    # that stream, so giving the goal the seed would have drawn changes nothing.
    env = ip.PlaygroundEnv()
    _, info = env.reset(seed=9)
    drawn = env.scene()
    env.reset(seed=9, options={"goal": info["goal"]})
    assert env.scene() == drawn
