"""The spaces of the Playground environments (one definition for the single and vector env)."""

import numpy as np
from gymnasium import spaces

from . import _native


def observation_space() -> spaces.Dict:
    """One world's observation: the agent's state [o_t, o_t - o_0] and the goal's token ids.

    Every entry of o_t lies in [-ARENA, ARENA] (positions are clipped to the arena; one-hots,
    sizes, colours and the ±1 flags are smaller), so every entry of the state lies within twice
    that, for the scenes the social partner organises."""
    bound = 2 * _native.ARENA
    return spaces.Dict(
        {
            "observation": spaces.Box(-bound, bound, (_native.STATE_DIM,), np.float32),
            "goal": spaces.MultiDiscrete(
                np.full(_native.MAX_TOKENS, _native.VOCAB_SIZE), dtype=np.int64
            ),
        }
    )


def action_space() -> spaces.Box:
    """One world's action: x and y moves and the gripper (closed when > 0)."""
    return spaces.Box(-1.0, 1.0, (_native.ACTION_DIM,), np.float32)


def goal_list(goals) -> list[str]:
    """A goal set given by split name ("train", "test", "extra") or as a list of sentences."""
    if isinstance(goals, str):
        return _native.goal_set(goals)
    return [str(g) for g in goals]
