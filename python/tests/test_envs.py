"""The gymnasium environments and the vector env."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import marvel

IDS = ["marvel/Hopper-v2", "marvel/Reacher-v2", "marvel/Pusher-v2", "marvel/Thrower-v2",
       "marvel/InvertedDoublePendulum-v2"]


def test_every_task_is_registered_on_import():
    for env_id in IDS:
        assert env_id in gymnasium.registry, env_id
    assert set(IDS) == {f"marvel/{t['gym_id']}" for t in marvel.tasks()}


@pytest.mark.parametrize("env_id", IDS)
def test_env_checker_passes(env_id):
    env = gymnasium.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_spaces_are_float64_boxes_and_the_time_limit_truncates(env_id):
    env = gymnasium.make(env_id)
    spec = gymnasium.spec(env_id)
    assert env.observation_space.dtype == np.float64
    assert env.action_space.dtype == np.float64
    obs, _ = env.reset(seed=1)
    assert obs.shape == env.observation_space.shape
    # Zero actions keep Hopper healthy for a while, but not necessarily to the end: step until
    # the episode ends and check it ends by termination or exactly at the limit.
    t = 0
    while True:
        obs, r, term, trunc, info = env.step(np.zeros(env.action_space.shape))
        t += 1
        if term or trunc:
            break
    assert t <= spec.max_episode_steps
    assert trunc == (t == spec.max_episode_steps)


def test_a_seeded_episode_is_rollout_zero_of_marvel_rollout():
    log = marvel.rollout("reacher", 1, 11, threads=1)
    env = gymnasium.make("marvel/Reacher-v2")
    obs, _ = env.reset(seed=11)
    np.testing.assert_array_equal(obs, log["observations"][0])
    # Replaying the rollout's actions gives its observations and rewards, bit for bit.
    for t in range(int(log["lengths"][0])):
        obs, reward, term, trunc, _ = env.step(log["actions"][t])
        np.testing.assert_array_equal(obs, log["observations"][t + 1])
        assert reward == log["rewards"][t]


def test_render_gives_an_rgb_image():
    env = gymnasium.make("marvel/Hopper-v2", render_mode="rgb_array", width=64, height=48)
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    assert img.std() > 0


def test_a_wrong_action_shape_is_a_value_error():
    env = marvel.MarvelEnv("hopper")
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env._native.step(np.zeros(5))


@pytest.mark.parametrize("threads", [1, 3])
def test_the_vector_env_steps_like_sync_vector_env_of_single_envs(threads):
    n, steps = 4, 120
    mine = marvel.vector.make("marvel/Hopper-v2", num_envs=n, threads=threads,
                              max_episode_steps=50)
    theirs = gymnasium.vector.SyncVectorEnv(
        [lambda: gymnasium.make("marvel/Hopper-v2", max_episode_steps=50) for _ in range(n)]
    )
    o1, _ = mine.reset(seed=5)
    o2, _ = theirs.reset(seed=5)
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, size=(n, 3))
        r1 = mine.step(a)
        r2 = theirs.step(a)
        for x, y in zip(r1[:4], r2[:4]):
            np.testing.assert_array_equal(x, y)
        ended += int(np.sum(r1[2] | r1[3]))
    # The comparison went through autoresets (random actions end Hopper's episodes).
    assert ended >= n


def test_make_vec_builds_the_rust_vector_env():
    envs = gymnasium.make_vec("marvel/Hopper-v2", num_envs=2)
    assert isinstance(envs.unwrapped, marvel.vector.MarvelVectorEnv)
    assert envs.metadata["autoreset_mode"] == gymnasium.vector.AutoresetMode.NEXT_STEP
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (2, 11)
    out = envs.step(envs.action_space.sample())
    assert out[0].shape == (2, 11) and out[1].dtype == np.float64


def test_the_vector_env_refuses_actions_of_the_wrong_shape():
    envs = marvel.vector.make("marvel/Hopper-v2", num_envs=2)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        envs._native.step(np.zeros((3, 3)))
