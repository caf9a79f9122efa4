"""marvel's MuJoCo tasks as gymnasium environments (``marvel/Hopper-v2``, ...).

Each environment steps marvel's own environment (MuJoCo 2.2 through marvel's FFI, the same
code as ``marvel rollout``): observation, reward, termination and reset noise are marvel's.
The time limit is gymnasium's ``TimeLimit`` wrapper, added by ``gymnasium.make`` from the
``max_episode_steps`` each id is registered with (the task's episode length).

Seeding: ``reset(seed=s)`` draws the reset noise from marvel's stream of rollout 0 of
``marvel rollout --seed s``, so an episode seeded ``s`` under a policy's actions is rollout 0
of that batch. A reset without a seed continues the stream; the first reset without any seed
takes one from ``self.np_random``.
"""

from __future__ import annotations

import functools
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from marvel import _native

#: The id prefix of marvel's environments.
NAMESPACE = "marvel"


@functools.lru_cache(maxsize=None)
def _tasks() -> tuple:
    return tuple(_native.tasks())


def _task(name: str) -> dict:
    for t in _tasks():
        if t["name"] == name:
            return t
    known = ", ".join(t["name"] for t in _tasks())
    raise ValueError(f"unknown task {name!r}; known tasks: {known}")


class MarvelEnv(gymnasium.Env):
    """One of marvel's MuJoCo tasks (``task`` is marvel's name: ``hopper``, ``reacher``, ...).

    Observation and action spaces are float64 boxes (the action box is the model's control
    range). ``step`` returns gymnasium's 5-tuple; ``info["diverged"]`` is true when MuJoCo
    reported an unstable simulation (or the action was not finite), which also terminates the
    episode. ``render_mode="rgb_array"`` renders with marvel's OSMesa renderer (the camera of
    ``marvel render``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": None}

    def __init__(
        self,
        task: str,
        render_mode: str | None = None,
        model: str | None = None,
        width: int = 480,
        height: int = 480,
    ):
        info = _task(task)
        self._native = _native.NativeEnv(task, model)
        self.task = task
        low = np.array([r[0] for r in info["ctrl_range"]], dtype=np.float64)
        high = np.array([r[1] for r in info["ctrl_range"]], dtype=np.float64)
        self.action_space = spaces.Box(low, high, dtype=np.float64)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(info["obs_dim"],), dtype=np.float64
        )
        self.dt = info["dt"]
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.dt)))
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: expected one of {self.metadata['render_modes']} or None, "
                f"found {render_mode!r}"
            )
        self.render_mode = render_mode
        self._size = (width, height)
        self._renderer = None
        self._seeded = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            native_seed = int(seed)
        elif not self._seeded:
            native_seed = int(self.np_random.integers(0, 2**63))
        else:
            native_seed = None
        self._seeded = True
        obs = self._native.reset(native_seed)
        return obs, {}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64).reshape(self.action_space.shape)
        obs, reward, terminated, diverged = self._native.step(action)
        return obs, reward, terminated, False, {"diverged": diverged}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = self._native.renderer(*self._size)
        return self._native.render(self._renderer)

    def close(self):
        self._renderer = None


def register_envs() -> list[str]:
    """Registers ``marvel/<gym id>`` for every task (done on ``import marvel``); returns the
    ids. Each id has the task's ``max_episode_steps`` and a vector entry point
    (``gymnasium.make_vec`` builds a :class:`marvel.vector.MarvelVectorEnv`)."""
    ids = []
    for t in _tasks():
        env_id = f"{NAMESPACE}/{t['gym_id']}"
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="marvel.env:MarvelEnv",
                vector_entry_point="marvel.vector:MarvelVectorEnv",
                max_episode_steps=t["max_episode_steps"],
                kwargs={"task": t["name"]},
            )
        ids.append(env_id)
    return ids
