"""Steps per second of the Playground from Python, on one core: the single env (the class, and
through `gymnasium.make`'s wrappers), the native vector env at 1, 8 and 64 worlds, the Rust world
stepped by itself at the same sizes, and, when their checkout is given, the authors' Python
Playground in the same run.

    python python/bench.py [--authors-checkout DIR --authors-python PY] [--json OUT] [--svg OUT]

A step of ours: the physics, the agent's state [o_t, o_t - o_0] written as float32, the goal's
tokens and the reward: with reward="step" whether the goal holds now, after every step, with
reward="final" only at the 50th step; and the social partner's descriptions at the end of every
episode. Theirs, three ways: `env.step` of `PlayGroundNavigationV1` alone (the physics and the
observation; it returns no reward), then the same work as ours: their reward function
(`get_reward_from_state`) after every step, or after the last one only, and their descriptions
(`sample_descriptions_from_state`) at the end of every episode.
Every figure is world-steps per second, the best of `--repeat` timings."""

import argparse
import json
import os
import subprocess
import sys
import time

# The script sits beside the package's sources (which lack the built module): import the
# installed package, not python/imagine_playground.
HERE = os.path.dirname(os.path.abspath(__file__))
sys.path = [p for p in sys.path if os.path.abspath(p or ".") != HERE]

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import imagine_playground as ip  # noqa: E402

STEPS = ip.EPISODE_STEPS

# Times the authors' env in their own interpreter (their gym and pygame): imports their class
# from the checkout and steps it; nothing of theirs is copied here.
AUTHORS_TIMER = r"""
import json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
from src.playground_env.playgroundnavv1 import PlayGroundNavigationV1
from src.playground_env.reward_function import get_reward_from_state, sample_descriptions_from_state
goals, episodes, repeat, work = json.loads(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
env = PlayGroundNavigationV1(display=False)
rng = np.random.default_rng(0)
actions = rng.uniform(-1, 1, (50, 3))
best = 0.0
for _ in range(repeat):
    t = time.perf_counter()
    for e in range(episodes):
        goal = goals[e % len(goals)]
        env.reset_with_goal(goal)
        for a in actions:
            obs = env.step(a)[0]
            if work == "step":
                get_reward_from_state(obs, goal, env.params)
        if work == "final":
            get_reward_from_state(obs, goal, env.params)
        if work != "bare":
            sample_descriptions_from_state(obs, env.params)
    best = max(best, episodes * 50 / (time.perf_counter() - t))
print(json.dumps({"steps_per_second": best}))
"""

# What each row of theirs does (the row of ours doing the same work: the reward mode of the key).
AUTHORS_WORK = {
    "bare": "authors' env, step only",
    "step": "authors' env + reward every step",
    "final": "authors' env + reward at the end",
}


def best_of(repeat, f):
    return max(f() for _ in range(repeat))


def single_env(episodes, make=False, reward="step"):
    env = gym.make(ip.ENV_ID, reward=reward) if make else ip.PlaygroundEnv(reward=reward)
    actions = np.random.default_rng(0).uniform(-1, 1, (STEPS, 3)).astype(np.float32)
    env.reset(seed=0)
    t = time.perf_counter()
    for _ in range(episodes):
        env.reset()
        for a in actions:
            env.step(a)
    return episodes * STEPS / (time.perf_counter() - t)


def vector_env(n, calls, reward):
    env = ip.PlaygroundVectorEnv(n, reward=reward)
    actions = np.random.default_rng(0).uniform(-1, 1, (64, n, 3)).astype(np.float32)
    env.reset(seed=0)
    t = time.perf_counter()
    for k in range(calls):
        env.step(actions[k % 64])
    return n * calls / (time.perf_counter() - t)


def authors_env(checkout, python, episodes, repeat, work):
    goals = ip.goal_set("train")
    out = subprocess.run(
        [python, "-c", AUTHORS_TIMER, checkout, json.dumps(goals), str(episodes), str(repeat), work],
        capture_output=True, text=True, timeout=1800,
    )
    if out.returncode != 0:
        raise SystemExit(f"authors' env failed ({python}):\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])["steps_per_second"]


def svg(rows, path):
    """A horizontal bar chart of steps/s on a log scale."""
    w, left, bar, gap = 760, 260, 22, 8
    top = 40
    h = top + len(rows) * (bar + gap) + 40
    vmax = max(v for _, v in rows)
    lo, hi = 2.0, np.log10(vmax) + 0.3
    scale = lambda v: left + (np.log10(max(v, 10**lo)) - lo) / (hi - lo) * (w - left - 100)
    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="13">',
        f'<rect width="{w}" height="{h}" fill="white"/>',
        f'<text x="{left}" y="22" font-size="14">world-steps per second, one core (log scale)</text>',
    ]
    for e in range(int(lo), int(hi) + 1):
        x = scale(10**e)
        parts.append(f'<line x1="{x:.1f}" y1="{top - 6}" x2="{x:.1f}" y2="{h - 34}" stroke="#ddd"/>')
        parts.append(f'<text x="{x:.1f}" y="{h - 18}" text-anchor="middle">1e{e}</text>')
    for i, (name, v) in enumerate(rows):
        y = top + i * (bar + gap)
        colour = "#c44" if name.startswith("authors") else "#48c"
        parts.append(f'<text x="{left - 8}" y="{y + 16}" text-anchor="end">{name}</text>')
        parts.append(f'<rect x="{left}" y="{y}" width="{scale(v) - left:.1f}" height="{bar}" fill="{colour}"/>')
        parts.append(f'<text x="{scale(v) + 6:.1f}" y="{y + 16}">{v:,.0f}</text>')
    parts.append("</svg>")
    with open(path, "w") as f:
        f.write("\n".join(parts) + "\n")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--authors-checkout", help="the authors' repository checkout (flowersteam/Imagine)")
    p.add_argument("--authors-python", default=sys.executable, help="interpreter with their gym, pygame, matplotlib")
    p.add_argument("--core", type=int, default=None, help="pin to this core (default: the last one)")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--scale", type=float, default=1.0, help="multiply every step count")
    p.add_argument("--json", help="write the figures here")
    p.add_argument("--svg", help="write the bar chart here")
    a = p.parse_args()
    core = a.core if a.core is not None else max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    s = lambda n: max(1, int(n * a.scale))
    res = {}
    res["single env (PlaygroundEnv)"] = best_of(a.repeat, lambda: single_env(s(400)))
    res["single env (gymnasium.make)"] = best_of(a.repeat, lambda: single_env(s(200), make=True))
    res["single env, reward=final"] = best_of(a.repeat, lambda: single_env(s(400), reward="final"))
    for reward in ("step", "final"):
        for n in (1, 8, 64):
            calls = s(400_000 // n if n > 1 else 40_000)
            res[f"vector env, {n} worlds, reward={reward}"] = best_of(
                a.repeat, lambda: vector_env(n, calls, reward)
            )
            res[f"Rust world, {n} worlds, reward={reward}"] = best_of(
                a.repeat, lambda: ip.rust_world_steps_per_second(n, s(2_000_000 // n), 0, reward)
            )
    res["Rust world, 64 worlds, physics only"] = best_of(
        a.repeat, lambda: ip.rust_world_steps_per_second(64, s(4_000_000 // 64), 0, None)
    )
    if a.authors_checkout:
        for work, name in AUTHORS_WORK.items():
            res[name] = authors_env(
                a.authors_checkout, a.authors_python, s(40 if work == "bare" else 10), a.repeat, work
            )
    else:
        print("authors' env: skipped (no --authors-checkout given)")
    width = max(len(k) for k in res)
    for k, v in res.items():
        print(f"{k:<{width}}  {v:>14,.0f} steps/s")
    ratios = {}
    for reward in ("step", "final"):
        v = res[f"vector env, 64 worlds, reward={reward}"]
        ratios[f"vector 64 / Rust world 64, reward={reward}"] = v / res[f"Rust world, 64 worlds, reward={reward}"]
        ratios[f"vector 64 / Rust physics only 64, reward={reward}"] = v / res["Rust world, 64 worlds, physics only"]
    if a.authors_checkout:
        bare = res[AUTHORS_WORK["bare"]]
        for k in ("single env (PlaygroundEnv)", "vector env, 64 worlds, reward=step",
                  "vector env, 64 worlds, reward=final"):
            ratios[f"{k} / {AUTHORS_WORK['bare']}"] = res[k] / bare
        for reward in ("step", "final"):
            single = "single env (PlaygroundEnv)" if reward == "step" else "single env, reward=final"
            for k in (single, f"vector env, 64 worlds, reward={reward}"):
                ratios[f"{k} / {AUTHORS_WORK[reward]}"] = res[k] / res[AUTHORS_WORK[reward]]
    for k, v in ratios.items():
        print(f"{k}: {v:,.2f}")
    meta = {"core": core, "repeat": a.repeat, "python": sys.version.split()[0], "numpy": np.__version__,
            "gymnasium": gym.__version__}
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"steps_per_second": res, "ratios": ratios, "meta": meta}, f, indent=1)
    if a.svg:
        svg(list(res.items()), a.svg)


if __name__ == "__main__":
    main()
