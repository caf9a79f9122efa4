"""N of marvel's environments stepped together on Rust threads, as a gymnasium ``VectorEnv``.

    envs = marvel.vector.make("marvel/Hopper-v2", num_envs=8)
    envs = gymnasium.make_vec("marvel/Hopper-v2", num_envs=8)   # the same class

A step copies the batch of actions, releases the GIL and steps every environment on a pool of
Rust threads (``threads``, default one per core, at most one per environment), then returns
batched numpy arrays. Autoreset is gymnasium's ``AutoresetMode.NEXT_STEP`` (its default): the
step after an episode ends (terminated, or truncated by the time limit) resets that
environment, ignores its action and returns its first observation with reward 0 and both
flags false. ``reset(seed=s)`` seeds environment ``i`` with ``s + i``, as gymnasium's
``SyncVectorEnv`` does, so this class steps exactly like ``SyncVectorEnv`` of ``marvel/...``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from marvel import _native
from marvel.env import NAMESPACE, MarvelEnv


class MarvelVectorEnv(VectorEnv):
    """``num_envs`` environments of marvel's task ``task`` (``hopper``, ...)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        task: str,
        num_envs: int,
        threads: int | None = None,
        max_episode_steps: int | None = None,
        model: str | None = None,
    ):
        single = MarvelEnv(task, model=model)
        self.task = task
        self.num_envs = num_envs
        self.single_observation_space = single.observation_space
        self.single_action_space = single.action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        self._native = _native.NativeVectorEnv(
            task, num_envs, threads, max_episode_steps, model
        )
        self.threads = self._native.threads
        self._seeded = False

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        if isinstance(seed, (list, tuple)):
            if len(seed) != self.num_envs:
                raise ValueError(
                    f"seed: expected {self.num_envs} seeds (one per environment), found {len(seed)}"
                )
            super().reset(seed=None)
            seeds = [None if s is None else int(s) for s in seed]
        else:
            super().reset(seed=seed)
            if seed is not None:
                seeds = [int(seed) + i for i in range(self.num_envs)]
            elif not self._seeded:
                seeds = [int(s) for s in self.np_random.integers(0, 2**63, size=self.num_envs)]
            else:
                seeds = None
        self._seeded = True
        return self._native.reset(seeds), {}

    def step(self, actions):
        actions = np.ascontiguousarray(actions, dtype=np.float64).reshape(self.action_space.shape)
        obs, rewards, terminated, truncated, diverged = self._native.step(actions)
        infos = {}
        if diverged.any():
            infos = {"diverged": diverged, "_diverged": np.ones(self.num_envs, dtype=bool)}
        return obs, rewards, terminated, truncated, infos


def make(env_id: str, num_envs: int, threads: int | None = None, **kwargs) -> MarvelVectorEnv:
    """The vector env of a registered ``marvel/...`` id (or of marvel's task name)."""
    task = env_id
    if env_id.startswith(NAMESPACE + "/"):
        spec = gymnasium.spec(env_id)
        task = spec.kwargs["task"]
        kwargs.setdefault("max_episode_steps", spec.max_episode_steps)
    return MarvelVectorEnv(task, num_envs=num_envs, threads=threads, **kwargs)
