"""IMAGINE's Playground (Colas et al., NeurIPS 2020) for Python: the Rust world as a
`gymnasium.Env` and a native `gymnasium.vector.VectorEnv`, its goal sets and goal imagination,
and a trained agent. Importing registers `imagine/Playground-v0` with gymnasium."""

import gymnasium as gym

from . import _native
from ._native import (
    EPISODE_STEPS,
    MAX_TOKENS,
    VOCAB_SIZE,
    VOCABULARY,
    ActionError,
    EpisodeOverError,
    GoalError,
    GoalGenerator,
    SceneError,
    coverage_precision,
    decode_tokens,
    encode_tokens,
    goal_set,
    goal_split,
    replay_scenario,
    rust_world_steps_per_second,
    shared_file,
)
from .env import PlaygroundEnv
from .vector import PlaygroundVectorEnv

ENV_ID = "imagine/Playground-v0"

__all__ = [
    "ENV_ID",
    "EPISODE_STEPS",
    "MAX_TOKENS",
    "VOCAB_SIZE",
    "VOCABULARY",
    "ActionError",
    "EpisodeOverError",
    "GoalError",
    "GoalGenerator",
    "PlaygroundEnv",
    "PlaygroundVectorEnv",
    "SceneError",
    "coverage_precision",
    "decode_tokens",
    "encode_tokens",
    "goal_set",
    "goal_split",
    "replay_scenario",
    "rust_world_steps_per_second",
    "shared_file",
]

if _native.HAS_AGENT:
    from ._native import CheckpointError
    from .agent import Agent, evaluate, evaluation_goals

    __all__ += ["Agent", "CheckpointError", "evaluate", "evaluation_goals"]

if ENV_ID not in gym.registry:
    gym.register(
        id=ENV_ID,
        entry_point="imagine_playground.env:PlaygroundEnv",
        vector_entry_point="imagine_playground.vector:PlaygroundVectorEnv",
    )
