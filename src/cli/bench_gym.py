# gymnasium's side of `marvel bench gym`: the Python loop a gymnasium user writes, on one
# thread, for exactly `steps` environment steps, and the bare mj_step loop of the same model.
#
#   python bench_gym.py GYM_ID STEPS SEED RESET_EVERY
#
# The env loop: uniform random actions (`action_space.sample()`), reset when gymnasium's
# episode ends (terminated by the task's rule or truncated by the TimeLimit), as
# `marvel rollout` does without a policy; every observation, action and reward is kept in
# Python lists, the least a logger does. Timed from the first reset to the last step; the
# interpreter start, the imports and gym.make are not timed (they are timed on marvel's side,
# which runs as a whole process).
#
# The bare loop: the same MjModel, `steps` environment steps of `frame_skip` mj_step calls each
# with uniform random controls drawn beforehand, reset to the initial state every RESET_EVERY
# steps (marvel's mean episode length, so both bare loops see episodes of one length).
#
# Prints one JSON object: wall-clock seconds and process CPU seconds of each loop.
import json
import sys
import time

import gymnasium as gym
import mujoco
import numpy as np

gym_id, steps, seed, reset_every = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
env = gym.make(gym_id)
env.action_space.seed(seed)

start, cpu = time.perf_counter(), time.process_time()
observations, actions, rewards = [], [], []
obs, _ = env.reset(seed=seed)
observations.append(obs)
episodes = 1
for _ in range(steps):
    a = env.action_space.sample()
    obs, r, terminated, truncated, _ = env.step(a)
    observations.append(obs)
    actions.append(a)
    rewards.append(r)
    if terminated or truncated:
        obs, _ = env.reset()
        observations.append(obs)
        episodes += 1
env_seconds, env_cpu = time.perf_counter() - start, time.process_time() - cpu

raw = env.unwrapped
model, data, frame_skip = raw.model, raw.data, raw.frame_skip
rng = np.random.default_rng(seed)
low, high = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
controls = rng.uniform(low, high, size=(steps, model.nu))
mujoco.mj_resetData(model, data)
start, cpu = time.perf_counter(), time.process_time()
for t in range(steps):
    if t % reset_every == 0:
        mujoco.mj_resetData(model, data)
    data.ctrl[:] = controls[t]
    mujoco.mj_step(model, data, frame_skip)
bare_seconds, bare_cpu = time.perf_counter() - start, time.process_time() - cpu

print(
    json.dumps(
        {
            "gym_id": gym_id,
            "steps": steps,
            "episodes": episodes,
            "env_seconds": env_seconds,
            "bare_seconds": bare_seconds,
            "env_cpu": env_cpu,
            "bare_cpu": bare_cpu,
            "frame_skip": int(frame_skip),
            "mujoco_version": mujoco.__version__,
            "gymnasium_version": gym.__version__,
        }
    )
)
