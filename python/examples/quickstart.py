"""marvel from Python, cell by cell: verify a Table 1 policy, roll out a MuJoCo task, step the
vector env. Run it with `.venv/bin/python python/examples/quickstart.py`.
"""

# %% Verify a policy for the Table 1 benchmark lin-pendulum.
import pathlib

import gymnasium
import numpy as np

import marvel

here = pathlib.Path(__file__).resolve().parent
policy = here.parent / "tests" / "fixtures" / "lin_pendulum_verified.json"
cert = marvel.verify("lin-pendulum", policy)
print(cert.verdict)
print("loss", cert.loss, "k", cert.k, "scope", cert.scope)

# %% Sample rollouts of Hopper (uniform random actions): the HDF5 log's arrays.
log = marvel.rollout("hopper", n=8, seed=0)
lengths = log["lengths"]
print(f"{len(lengths)} rollouts, {lengths.sum()} steps, mean length {lengths.mean():.1f}")
first = log["observations"][log["state_offsets"][0] : log["state_offsets"][1]]
print("rollout 0:", first.shape[0], "observations of", first.shape[1], "values")

# %% One environment through gymnasium.
env = gymnasium.make("marvel/Hopper-v2")
obs, info = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
print("one step, reward", round(reward, 3))

# %% The vector env: 8 Hoppers stepped on Rust threads.
envs = marvel.vector.make("marvel/Hopper-v2", num_envs=8)
obs, infos = envs.reset(seed=0)
episodes = 0
for _ in range(200):
    obs, rewards, terminated, truncated, infos = envs.step(envs.action_space.sample())
    episodes += int(np.sum(terminated | truncated))
print(f"vector env: {envs.num_envs} envs on {envs.threads} threads, {episodes} episodes ended in 200 steps")
