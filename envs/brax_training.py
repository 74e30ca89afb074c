"""brax training wrappers for qpjax envs: pass :func:`wrap_for_brax_training` as
``brax.training.agents.ppo.train(..., wrap_env_fn=wrap_for_brax_training)``.

brax's own ``AutoResetWrapper`` puts back the *first* initial state of each env
(``pipeline_state`` and ``obs`` only): every episode would replay the same target
and current, and the env's ``info`` (target, current, step count) would never be
reset. :class:`AutoReset` draws a fresh initial state from the env's ``reset``
with a new key each time an episode ends (``reset`` runs only on the steps
where some episode ended), and keeps brax's episode bookkeeping
(``steps``, ``truncation``, ``episode_done``, ``episode_metrics``). Vmap and
episode wrappers are brax's.

jax ≥ 0.11 removed ``jax.device_put_replicated``, which brax 0.14.2's PPO calls
(seen on the GPU machine's jax 0.11.2). :func:`ensure_brax_compat` puts back the
drop-in replacement from jax's pmap migration guide (a stacked copy per device,
sharded over them) where it is missing. It is an explicit call, never made at
import (importing this module changes nothing in jax):
:func:`qpjax.envs.training.train` makes it right before it runs brax's PPO, and
code that calls ``brax.training.agents.ppo.train`` itself on jax ≥ 0.11 makes it
before that call.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

from qpjax.errors import ConfigurationError

BRAX_KEYS = ("steps", "truncation", "episode_done", "episode_metrics")


def _device_put_replicated(x, devices):
    """``x`` stacked once per device along a new leading axis, sharded over ``devices``."""
    mesh = jax.sharding.Mesh(np.array(devices), ("devices",))
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("devices"))
    return jax.tree.map(lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices)), sharding), x)


def ensure_brax_compat() -> None:
    """Give jax back ``device_put_replicated`` where it was removed (jax ≥ 0.11), for
    brax 0.14.2's PPO; a no-op where jax has it. Call it before brax's PPO."""
    try:
        with warnings.catch_warnings():  # jax < 0.11 warns that the name is deprecated
            warnings.simplefilter("ignore", DeprecationWarning)
            present = callable(getattr(jax, "device_put_replicated", None))
    except AttributeError:
        present = False
    if not present:
        jax.device_put_replicated = _device_put_replicated


class AutoReset:
    """Reset each env whose episode ended, with a fresh key (batched state)."""

    def __init__(self, env):
        self.env = env

    def __getattr__(self, name):
        if name == "__setstate__":
            raise AttributeError(name)
        return getattr(self.env, name)

    def reset(self, rng):
        keys = jax.vmap(jax.random.split)(rng)
        state = self.env.reset(keys[:, 0])
        state.info["reset_key"] = keys[:, 1]
        return state

    def step(self, state, action):
        if "steps" in state.info:
            state.info["steps"] = jnp.where(state.done, 0.0, state.info["steps"])
        state = state.replace(done=jnp.zeros_like(state.done))
        state = self.env.step(state, action)
        keys = jax.vmap(jax.random.split)(state.info["reset_key"])
        done = state.done > 0

        def pick(new, old):
            return jnp.where(done.reshape(done.shape + (1,) * (old.ndim - done.ndim)), new, old)

        def with_resets(state):
            fresh = self.env.reset(keys[:, 0])
            info = {
                k: (v if k in BRAX_KEYS + ("reset_key",) else jax.tree.map(pick, fresh.info[k], v))
                for k, v in state.info.items()
            }
            return state.replace(
                pipeline_state=jax.tree.map(pick, fresh.pipeline_state, state.pipeline_state),
                obs=pick(fresh.obs, state.obs),
                info=info,
            )

        # fresh initial states are drawn only on the steps where some episode ended
        # (with fixed-length episodes, one step in episode_length)
        state = jax.lax.cond(jnp.any(done), with_resets, lambda s: s, state)
        return state.replace(info=dict(state.info, reset_key=keys[:, 1]))


def wrap_for_brax_training(env, episode_length: int = 1000, action_repeat: int = 1, randomization_fn=None):
    """Vmap, episode and fresh-key autoreset wrappers (brax's ``wrap_env_fn`` signature)."""
    if randomization_fn is not None:
        raise ConfigurationError(
            "domain randomization by brax's randomization_fn is not supported by qpjax envs; "
            "their reset randomizes targets and currents"
        )
    return AutoReset(EpisodeWrapper(VmapWrapper(env), episode_length, action_repeat))
