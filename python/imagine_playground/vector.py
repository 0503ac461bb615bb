"""N Playground worlds as one native `gymnasium.vector.VectorEnv` (next-step autoreset)."""

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from . import _native
from ._spaces import action_space, goal_list, observation_space
from .env import check_options, scene_text

VECTOR_RESET_OPTIONS = ("goal", "goals", "scenes")


def _per_world(name, value, n):
    if value is None:
        return [None] * n
    value = list(value)
    if len(value) != n:
        raise ValueError(f"reset option {name!r}: expected {n} entries (one per world), got {len(value)}")
    return value


class PlaygroundVectorEnv(gym.vector.VectorEnv):
    """`num_envs` Playground worlds stepped together in Rust with the interpreter released.

    `reward` as for `PlaygroundEnv` ("step" or "final"). A world whose episode ended (truncated after 50 steps) starts its next one on the next
    step, which ignores its action and returns the new episode's first observation with reward 0
    (gymnasium's next-step autoreset). Reset options: `goal` (every world), `goals` and `scenes`
    (one per world). `info["descriptions"]` holds the social partner's descriptions of the
    worlds whose episode ended at this step (`info["descriptions"]["train"][i]`, with masks, the
    layout SyncVectorEnv gives), `info["is_success"]` whether their goal held; `info["goal"]` the
    goals of the worlds that started an episode.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs=1, goals="train", reward="step", render_mode=None):
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: the environment does not render")
        self.num_envs = int(num_envs)
        self._worlds = _native.Worlds(self.num_envs, goal_list(goals), True, reward)
        self.single_observation_space = observation_space()
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    def reset(self, *, seed=None, options=None):
        # gymnasium seeds the vector env's own generator from an int only.
        super().reset(seed=seed if isinstance(seed, int) else None)
        n = self.num_envs
        options = check_options(options, VECTOR_RESET_OPTIONS)
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(n)]
        else:
            seeds = _per_world("seed", seed, n)
        if "goal" in options and "goals" in options:
            raise ValueError("reset options: give 'goal' (every world) or 'goals', not both")
        goals = _per_world("goals", options.get("goals"), n)
        if "goal" in options:
            goals = [options["goal"]] * n
        scenes = _per_world("scenes", options.get("scenes"), n)
        chosen = [
            self._worlds.reset(i, seeds[i], goals[i], scene_text(scenes[i])) for i in range(n)
        ]
        states, tokens = self._worlds.observe()
        info = {"goal": np.array(chosen, dtype=object), "_goal": np.ones(n, dtype=bool)}
        return {"observation": states, "goal": tokens}, info

    def step(self, actions):
        if not isinstance(actions, np.ndarray):
            actions = np.asarray(actions)
        # The whole tuple, info included, is built natively (`Worlds.step` says how).
        return self._worlds.step(actions)

    def goals(self) -> list[str]:
        """Every world's current goal."""
        return [self._worlds.goal(i) for i in range(self.num_envs)]

    def descriptions(self, i: int) -> dict:
        """The social partner's descriptions of world `i`'s scene now."""
        return self._worlds.descriptions(i)

    def world_observation(self, i: int) -> np.ndarray:
        """World `i`'s o_t in the world's float64 (120 values)."""
        return np.asarray(self._worlds.world_observation(i))
