"""The environment state: a pytree with brax's field names, so brax's training
wrappers (``brax.envs.wrappers.training``) and PPO take qpjax envs as they are.

    State(pipeline_state: mjx.Data, obs: (obs_size,), reward: (), done: (),
          metrics: {name: ()}, info: {name: pytree})

``done`` is a float (1.0 = terminated), as in brax. ``info`` holds what the env
carries between steps (its target, current, step count, random key).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax


@jax.tree_util.register_dataclass
@dataclasses.dataclass
class State:
    pipeline_state: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict = dataclasses.field(default_factory=dict)
    info: dict = dataclasses.field(default_factory=dict)

    def replace(self, **changes) -> State:
        return dataclasses.replace(self, **changes)

    @property
    def data(self):
        """The ``mjx.Data`` (MuJoCo Playground's name for ``pipeline_state``)."""
        return self.pipeline_state
