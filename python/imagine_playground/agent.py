"""A trained IMAGINE agent: deterministic actions for (state, goal), and its evaluation."""

import json
import os

import numpy as np

from . import _native
from .vector import PlaygroundVectorEnv


def _goal_strings(goal, n: int) -> list[str]:
    if isinstance(goal, str):
        return [goal] * n
    arr = np.asarray(goal)
    if arr.dtype.kind in "iu":  # token ids, as in the observation's "goal"
        arr = arr.reshape(-1, _native.MAX_TOKENS)
        return [_native.decode_tokens(row.tolist()) for row in arr]
    goals = [str(g) for g in arr.reshape(-1)]
    if len(goals) != n:
        raise ValueError(f"goal: expected one goal per state ({n}), got {len(goals)}")
    return goals


class Agent:
    """A policy of a run's checkpoint or the authors' published agent (the same networks and
    loaders `playground evaluate` uses). `act` is deterministic: no exploration noise."""

    def __init__(self, native):
        self._native = native

    @classmethod
    def from_checkpoint(cls, path) -> "Agent":
        """Our checkpoint directory (`actor.bpk` + `encoder.bpk` or `reward.bpk`)."""
        return cls(_native.Agent.load_checkpoint(os.fspath(path)))

    @classmethod
    def from_authors(cls, path=None) -> "Agent":
        """The authors' checkpoint directory (default: the shared `data/authors_checkpoint`)."""
        if path is None:
            path = _native.shared_file("data/authors_checkpoint")
        return cls(_native.Agent.load_authors(os.fspath(path)))

    def act(self, observation, goal=None) -> np.ndarray:
        """Actions for states. `observation`: an observation dict (its token ids give the goal
        when `goal` is None), or states of shape (240,) or (n, 240); `goal`: a sentence, one per
        state, or token ids. Returns float32 actions of shape (3,) or (n, 3)."""
        if isinstance(observation, dict):
            if goal is None:
                goal = observation["goal"]
            observation = observation["observation"]
        states = np.asarray(observation, dtype=np.float32)
        single = states.ndim == 1
        states = np.ascontiguousarray(states.reshape(-1, states.shape[-1]))
        if goal is None:
            raise ValueError("goal: give the goal (or an observation dict that holds it)")
        actions = self._native.act(states, _goal_strings(goal, states.shape[0]))
        return actions[0] if single else actions

    def embed(self, goals) -> np.ndarray:
        """The goal embeddings (n x 100) the policy gets."""
        return self._native.embed([goals] if isinstance(goals, str) else list(goals))


def evaluation_goals() -> list[str]:
    """The goals `playground evaluate` runs: the train goals, then the test goals."""
    return _native.goal_set("train") + _native.goal_set("test")


def evaluate(agent: Agent, goals=None, episodes=1, seed=0, batch=64) -> dict:
    """Success rates of `agent` over `goals` (default: train then test), `episodes` deterministic
    episodes each, in the scenes `playground evaluate --seed SEED` gives them, stepped in a
    vector env of `batch` worlds. Returns `per_goal` rates and their means `sr_train` / `sr_test`
    over the goals of each split."""
    goals = evaluation_goals() if goals is None else list(goals)
    reps = [episodes] * len(goals) if isinstance(episodes, int) else list(episodes)
    jobs = [(g, r) for g, k in zip(goals, reps) for r in range(k)]
    wins = {g: 0 for g in goals}
    for start in range(0, len(jobs), batch):
        chunk = jobs[start : start + batch]
        env = PlaygroundVectorEnv(len(chunk), goals=[g for g, _ in chunk])
        scenes = [json.loads(_native.evaluation_scene(g, seed, r)) for g, r in chunk]
        obs, _ = env.reset(options={"goals": [g for g, _ in chunk], "scenes": scenes})
        names = [g for g, _ in chunk]
        for _ in range(_native.EPISODE_STEPS):
            obs, reward, _, truncated, _ = env.step(agent.act(obs["observation"], names))
        assert truncated.all(), "every evaluation episode ends after its 50 steps"
        for (g, _), r in zip(chunk, reward):
            wins[g] += int(r == 1.0)
    per_goal = {g: wins[g] / k for g, k in zip(goals, reps) if k > 0}
    out = {"per_goal": per_goal, "episodes": len(jobs)}
    for split in ("train", "test"):
        rates = [v for g, v in per_goal.items() if _native.goal_split(g)[0] == split]
        out[f"sr_{split}"] = float(np.mean(rates)) if rates else None
    return out
