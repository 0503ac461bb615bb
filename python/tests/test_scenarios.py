"""The Python env replays the authors' reference scenarios exactly like the Rust world."""

import json

import numpy as np

import imagine_playground as ip


def load_scenarios():
    path = ip.shared_file("data/playground_scenarios_sample.jsonl")
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def test_all_reference_scenarios_replay_exactly():
    scenarios = load_scenarios()
    assert len(scenarios) == 90
    env = ip.PlaygroundEnv()
    worst = 0.0
    for sc in scenarios:
        rust = ip.replay_scenario(json.dumps(sc))
        obs, _ = env.reset(options={"scene": sc["objects"], "goal": "Go left"})
        o0 = env.world_observation()
        assert o0.tolist() == rust["observations"][0], sc["id"]
        # The actions as the Rust loader read them (float64; some outside [-1, 1]): serde_json
        # and Python's json may round a decimal differently in the last bit.
        assert np.allclose(rust["actions"], sc["actions"], rtol=1e-15, atol=0)
        for t, a in enumerate(rust["actions"]):
            obs, r, _, tr, info = env.step(np.asarray(a, dtype=np.float64))
            o = env.world_observation()
            assert o.tolist() == rust["observations"][t + 1], (sc["id"], t)
            assert np.array_equal(obs["observation"][:120], o.astype(np.float32))
            # The second half, kept up to date entry by entry, is o_t - o_0 rounded after the
            # subtraction in float64, as a state written whole would be.
            assert np.array_equal(obs["observation"][120:], (o - o0).astype(np.float32)), (sc["id"], t)
        assert tr
        worst = max(worst, float(np.max(np.abs(o - np.asarray(sc["final_observation"])))))
        assert info["descriptions"] == sc["descriptions"], sc["id"]
        assert info["descriptions"] == rust["descriptions"], sc["id"]
    assert worst < 1e-6, worst


def test_the_vector_env_replays_them_too():
    scenarios = load_scenarios()[:30]
    rusts = [ip.replay_scenario(json.dumps(s)) for s in scenarios]
    env = ip.PlaygroundVectorEnv(len(scenarios))
    env.reset(options={"scenes": [s["objects"] for s in scenarios], "goal": "Go top"})
    for t in range(50):
        a = np.array([s["actions"][t] for s in rusts], dtype=np.float64)
        _, _, _, tr, info = env.step(a)
    assert tr.all()
    for k, s in enumerate(scenarios):
        assert {x: info["descriptions"][x][k] for x in ("train", "test", "extra")} == s["descriptions"]
        assert env.world_observation(k).tolist() == rusts[k]["observations"][-1], s["id"]
        assert np.max(np.abs(env.world_observation(k) - np.asarray(s["final_observation"]))) < 1e-6
