"""Environments for learning with qpjax: pure JAX cores (brax / MuJoCo Playground
form), the QP action layer, and their Gymnasium faces.

==================================  ==========================================
``ArmReach``                        Panda (or ``robot="arm3"``; ``"arm3_scene"``: among
                                    obstacles), joint-torque actions (``arm_reach.py``)
``AUVStationKeeping``               8-thruster ROV, thrust actions (``auv_station_keeping.py``)
``EnvState``                        the cores' state, brax's field names (``state.py``;
                                    ``State`` is its deprecated former name)
``TaskSpaceEnv`` + ``ArmTwistLayer`` / ``AUVVelocityLayer``
                                    task-space actions through a qpjax
                                    controller (``action_layer.py``)
``GymEnv``, ``GymVectorEnv``, ``TaskSpaceAction``, ``TaskSpaceVectorAction``
                                    Gymnasium faces (``gym.py``)
``training``, ``apg``, ``shac``,    PPO (brax); analytic policy gradient and
``tuning``                          short-horizon actor–critic through the layer;
                                    differentiable gain tuning
==================================  ==========================================

Importing this package registers the Gymnasium ids::

    qpjax/ArmReach-v0                  raw torques           ArmReach
    qpjax/ArmReachTwist-v0             TCP twist via the QP  TaskSpaceEnv(ArmReach, ArmTwistLayer)
    qpjax/AUVStationKeeping-v0         raw thrusts           AUVStationKeeping
    qpjax/AUVStationKeepingTwist-v0    body twist via the QP TaskSpaceEnv(AUVStationKeeping, AUVVelocityLayer)
    qpjax/AUVStationKeepingWrench-v0   body wrench via the QP

``gymnasium.make(id)`` gives a :class:`GymEnv`, ``gymnasium.make_vec(id, num_envs=N)``
a :class:`GymVectorEnv` on the device.
"""

import gymnasium  # noqa: E402

import qpjax  # noqa: F401  (XLA flags and MUJOCO_GL before jax and mujoco start)
from qpjax.envs.action_layer import ArmTwistLayer, AUVVelocityLayer, TaskSpaceEnv  # noqa: E402
from qpjax.envs.arm_reach import ArmReach  # noqa: E402
from qpjax.envs.auv_station_keeping import AUVStationKeeping  # noqa: E402
from qpjax.envs.gym import GymEnv, GymVectorEnv, TaskSpaceAction, TaskSpaceVectorAction  # noqa: E402
from qpjax.envs.state import EnvState, __getattr__  # noqa: E402, F401  (__getattr__: the deprecated State)
from qpjax.errors import ConfigurationError

__all__ = [
    "ArmReach",
    "AUVStationKeeping",
    "ArmTwistLayer",
    "AUVVelocityLayer",
    "TaskSpaceEnv",
    "GymEnv",
    "GymVectorEnv",
    "TaskSpaceAction",
    "TaskSpaceVectorAction",
    "EnvState",
    "make_core",
    "IDS",
]


def _arm(**kw):
    return ArmReach(**kw)


def _arm_twist(layer_kwargs=None, **kw):
    return TaskSpaceEnv(ArmReach(**kw), ArmTwistLayer, **(layer_kwargs or {}))


def _auv(**kw):
    return AUVStationKeeping(**kw)


def _auv_twist(layer_kwargs=None, **kw):
    return TaskSpaceEnv(AUVStationKeeping(**kw), AUVVelocityLayer, mode="velocity", **(layer_kwargs or {}))


def _auv_wrench(layer_kwargs=None, **kw):
    return TaskSpaceEnv(AUVStationKeeping(**kw), AUVVelocityLayer, mode="wrench", **(layer_kwargs or {}))


CORES = {
    "ArmReach": _arm,
    "ArmReachTwist": _arm_twist,
    "AUVStationKeeping": _auv,
    "AUVStationKeepingTwist": _auv_twist,
    "AUVStationKeepingWrench": _auv_wrench,
}
IDS = tuple(f"qpjax/{name}-v0" for name in CORES)


def make_core(name: str, **kwargs):
    """The pure JAX core of a registered env, by name (``"ArmReachTwist"``) or id."""
    key = name.removeprefix("qpjax/").removesuffix("-v0")
    if key not in CORES:
        raise ConfigurationError(f"unknown env {name!r}; registered: {', '.join(IDS)}")
    return CORES[key](**kwargs)


def _make(name):
    def make(render_mode=None, **kwargs):
        return GymEnv(make_core(name, **kwargs), render_mode=render_mode)

    return make


def _make_vec(name):
    def make_vec(num_envs=1, mesh="auto", **kwargs):
        return GymVectorEnv(make_core(name, **kwargs), num_envs, mesh)

    return make_vec


for _name in CORES:
    if f"qpjax/{_name}-v0" not in gymnasium.registry:
        gymnasium.register(
            id=f"qpjax/{_name}-v0",
            entry_point=_make(_name),
            vector_entry_point=_make_vec(_name),
            disable_env_checker=False,
        )
