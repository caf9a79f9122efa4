"""marvel from Python: verify a policy, sample rollouts, train, and step marvel's MuJoCo tasks
as gymnasium environments.

    import marvel
    cert = marvel.verify("cartpole", "policy.json")      # a Certificate
    log = marvel.rollout("hopper", n=10, seed=0)           # the HDF5 log's arrays
    env = gymnasium.make("marvel/Hopper-v2")              # MuJoCo 2.2 through marvel
    envs = marvel.vector.make("marvel/Hopper-v2", num_envs=8)

Importing the package registers the environments ``marvel/<gym id>`` with gymnasium: one per
task of ``marvel.tasks()``. Every call runs marvel's own code (the library behind the ``marvel``
command); errors are ``FileNotFoundError``, ``ValueError`` or ``RuntimeError`` with marvel's
message.
"""

from marvel._native import Certificate, __version__, rollout, train, verify
from marvel._native import tasks as _native_tasks

from marvel import env, vector
from marvel.env import MarvelEnv, register_envs

__all__ = [
    "Certificate",
    "MarvelEnv",
    "__version__",
    "env",
    "register_envs",
    "rollout",
    "tasks",
    "train",
    "vector",
    "verify",
]


def tasks():
    """marvel's MuJoCo tasks: one dict per task (``name``, ``gym_id``, ``obs_dim``,
    ``act_dim``, ``max_episode_steps``, ``frame_skip``, ``dt``, ``ctrl_range``)."""
    return _native_tasks()


register_envs()
