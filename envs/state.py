"""The environment state: a pytree with brax's field names, so brax's training
wrappers (``brax.envs.wrappers.training``) and PPO take qpjax envs as they are.

    EnvState(pipeline_state: mjx.Data, obs: (obs_size,), reward: (), done: (),
             metrics: {name: ()}, info: {name: pytree})

``done`` is a float (1.0 = terminated), as in brax. ``info`` holds what the env
carries between steps (its target, current, step count, random key).

``EnvState`` is the env's state; :class:`qpjax.context.State` is a controller's.
``State`` is this class's former name, still importable and deprecated.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any

import jax


@jax.tree_util.register_dataclass
@dataclasses.dataclass
class EnvState:
    pipeline_state: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict = dataclasses.field(default_factory=dict)
    info: dict = dataclasses.field(default_factory=dict)

    def replace(self, **changes) -> EnvState:
        return dataclasses.replace(self, **changes)

    @property
    def data(self):
        """The ``mjx.Data`` (MuJoCo Playground's name for ``pipeline_state``)."""
        return self.pipeline_state


def __getattr__(name):
    if name == "State":
        warnings.warn(
            "the env state State is now qpjax.envs.EnvState (qpjax.context.State is a controller's state)",
            DeprecationWarning,
            stacklevel=2,
        )
        return EnvState
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
