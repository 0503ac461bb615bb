"""The Playground as one `gymnasium.Env` (the world in Rust, one step per call)."""

import json

import gymnasium as gym
import numpy as np

from . import _native
from ._spaces import action_space, goal_list, observation_space

RESET_OPTIONS = ("goal", "scene")


def scene_text(scene) -> str | None:
    """A scene option (the scenario format's objects list, or its JSON text) as JSON text."""
    if scene is None or isinstance(scene, str):
        return scene
    return json.dumps(scene)


def check_options(options, allowed) -> dict:
    """The reset options, refusing keys the environment does not know."""
    options = {} if options is None else dict(options)
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"reset options {unknown}: expected keys among {list(allowed)}")
    return options


class PlaygroundEnv(gym.Env):
    """IMAGINE's Playground: 50 steps per episode, reward 1 while the goal holds in the scene.

    `goals`: the set a reset without a goal draws from ("train", "test", "extra" or a list of
    sentences). `reward`: "step" (after every step, whether the goal holds now) or "final" (only
    the 50th step is judged; the steps before get 0). Reset options: `goal` (a sentence of the grammar's words) and `scene` (three
    objects in the scenario format; default: the social partner organises the scene for the goal).
    """

    metadata = {"render_modes": []}

    def __init__(self, goals="train", reward="step", render_mode=None):
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: the environment does not render")
        self._worlds = _native.Worlds(1, goal_list(goals), False, reward)
        self.observation_space = observation_space()
        self.action_space = action_space()
        self._goal = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = check_options(options, RESET_OPTIONS)
        self._goal = self._worlds.reset(
            0, seed, options.get("goal"), scene_text(options.get("scene"))
        )
        states, tokens = self._worlds.observe()
        return {"observation": states[0], "goal": tokens[0]}, {"goal": self._goal}

    def step(self, action):
        if not isinstance(action, np.ndarray):
            action = np.asarray(action)
        state, tokens, reward, truncated = self._worlds.step_one(action)
        info = {"goal": self._goal}
        if truncated:
            info["descriptions"] = self._worlds.descriptions(0)
            info["is_success"] = reward == 1.0
        return {"observation": state, "goal": tokens}, reward, False, truncated, info

    @property
    def goal(self) -> str | None:
        """The episode's goal."""
        return self._goal

    def world_observation(self) -> np.ndarray:
        """o_t in the world's float64 (120 values), for exact comparisons."""
        return np.asarray(self._worlds.world_observation(0))

    def scene(self) -> list:
        """The objects now, in the scenario format."""
        return json.loads(self._worlds.scene(0))

    def descriptions(self) -> dict:
        """The social partner's descriptions of the scene now (train / test / extra)."""
        return self._worlds.descriptions(0)
