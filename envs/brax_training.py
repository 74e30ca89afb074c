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

With a :class:`ViolationCounter`, :class:`AutoReset` also adds up, per env, the
steps of the episode on which each hard limit was violated (the env's
:data:`~qpjax.envs.common.VIOLATIONS` metrics) and hands the finished
episodes' counts to the counter on the host as they end (one callback per
episode end, inside the jitted training step).

brax 0.14.2's PPO replicates its training state with
``jax.device_put_replicated`` and pmaps its training epoch and evaluator over
it. jax ≥ 0.11 removed that function (seen on the GPU machine's jax 0.11.2),
and the one jax 0.9 has shards on a mesh axis named ``_device_put_replicated``,
where the pmapped functions' outputs carry brax's axis ``i``: every one of
them compiles twice, once for the replicated state and once for its own
outputs (on the GPU, the Panda layer's training epoch compiles for minutes).
:func:`replicated_on_pmap_axis` puts a replacement on brax's axis in place for
the duration of a block (:func:`qpjax.envs.training.train` runs brax's PPO in
one); :func:`ensure_brax_compat` installs it only where jax lacks the function,
for code that calls ``brax.training.agents.ppo.train`` itself. Neither is done
at import (importing this module changes nothing in jax).
"""

from __future__ import annotations

import contextlib
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

from qpjax.envs.common import violation_metrics
from qpjax.errors import ConfigurationError

BRAX_KEYS = ("steps", "truncation", "episode_done", "episode_metrics")
COUNTS = "violation_steps"  # info key of the running episode's violation counts


class ViolationCounter:
    """Host-side totals of finished training episodes' hard-limit violations.

    :meth:`summary` after training: ``{"episodes": E, "steps": S, name:
    {"steps": s, "episodes": e}, …}``, per violation metric the env reports: the
    env steps on which it was violated and the episodes with at least one such
    step, over the ``E`` finished episodes of ``S`` env steps."""

    def __init__(self):
        self.episodes, self.steps = 0, 0
        self.counts: dict[str, dict[str, int]] = {}
        self._running = None  # add_steps: the running episodes' (lengths, counts)

    def add(self, done, lengths, counts) -> None:
        """Add the episodes that ended (``done (…, B)`` bool), their ``lengths`` and
        violation ``counts`` (``{name: (…, B)}``, steps per episode)."""
        done = np.asarray(done, bool)
        self.episodes += int(done.sum())
        self.steps += int(np.asarray(lengths)[done].sum())
        for name, c in counts.items():
            c = np.asarray(c)[done]
            total = self.counts.setdefault(name, {"steps": 0, "episodes": 0})
            total["steps"] += int(c.sum())
            total["episodes"] += int((c > 0).sum())

    def add_steps(self, ended, metrics) -> None:
        """Add a window of steps of ``B`` envs: ``ended (T, B)`` bool, an episode ended
        at that step (the next step starts a new one), ``metrics {name: (T, B)}`` the
        steps' violation metrics; an episode running at the window's end goes on in
        the next window's call."""
        ended = np.asarray(ended, bool)
        if self._running is None:
            self._running = (np.zeros(ended.shape[1:], int), {k: np.zeros(ended.shape[1:], int) for k in metrics})
        length, counts = self._running
        for t in range(ended.shape[0]):
            length += 1
            for k, m in metrics.items():
                counts[k] += np.asarray(m[t]) > 0
            self.add(ended[t], length, counts)
            length[ended[t]] = 0
            for c in counts.values():
                c[ended[t]] = 0

    def summary(self) -> dict:
        jax.effects_barrier()  # the callbacks of steps already dispatched
        return {"episodes": self.episodes, "steps": self.steps, **{k: dict(v) for k, v in self.counts.items()}}


# the axis name of brax's pmapped training functions (brax.training.agents.ppo.train)
PMAP_AXIS_NAME = "i"


def _device_put_replicated(x, devices):
    """``x`` stacked once per device along a new leading axis, sharded over
    ``devices`` on a mesh whose axis is brax's pmap axis (:data:`PMAP_AXIS_NAME`):
    the sharding a pmapped function's outputs carry, so that its first call (on
    these arrays) and its later calls (on its own outputs) share one compiled
    program. jax's own ``device_put_replicated`` names the axis
    ``_device_put_replicated``, and every brax training function then compiles
    twice."""
    mesh = jax.sharding.Mesh(np.array(devices), (PMAP_AXIS_NAME,))
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec(PMAP_AXIS_NAME))
    return jax.tree.map(lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices)), sharding), x)


def _jax_device_put_replicated():
    """jax's own ``device_put_replicated``, or ``None`` where it was removed (jax ≥ 0.11)."""
    with warnings.catch_warnings():  # jax < 0.11 warns that the name is deprecated
        warnings.simplefilter("ignore", DeprecationWarning)
        fn = getattr(jax, "device_put_replicated", None)
    return fn if callable(fn) else None


def ensure_brax_compat() -> None:
    """Give jax back ``device_put_replicated`` where it was removed (jax ≥ 0.11), for
    brax 0.14.2's PPO; a no-op where jax has it. Call it before brax's PPO."""
    if _jax_device_put_replicated() is None:
        jax.device_put_replicated = _device_put_replicated


@contextlib.contextmanager
def replicated_on_pmap_axis():
    """Within the block, ``jax.device_put_replicated`` is :func:`_device_put_replicated`
    (brax's PPO replicates its training state with it, then pmaps over it); the
    one jax had, or none, is put back after."""
    before = _jax_device_put_replicated()
    jax.device_put_replicated = _device_put_replicated
    try:
        yield
    finally:
        if before is None:
            del jax.device_put_replicated
        else:
            jax.device_put_replicated = before


class AutoReset:
    """Reset each env whose episode ended, with a fresh key (batched state); with a
    ``counter``, count the episodes' hard-limit violations (module docstring)."""

    def __init__(self, env, counter: ViolationCounter | None = None):
        self.env = env
        self.counter = counter

    def __getattr__(self, name):
        if name == "__setstate__":
            raise AttributeError(name)
        return getattr(self.env, name)

    def reset(self, rng):
        keys = jax.vmap(jax.random.split)(rng)
        state = self.env.reset(keys[:, 0])
        state.info["reset_key"] = keys[:, 1]
        if self.counter is not None:
            state.info[COUNTS] = {k: jnp.zeros(keys.shape[:1], jnp.int32) for k in violation_metrics(state.metrics)}
            state.info[COUNTS + "_length"] = jnp.zeros(keys.shape[:1], jnp.int32)
        return state

    def step(self, state, action):
        if "steps" in state.info:
            state.info["steps"] = jnp.where(state.done, 0.0, state.info["steps"])
        state = state.replace(done=jnp.zeros_like(state.done))
        state = self.env.step(state, action)
        keys = jax.vmap(jax.random.split)(state.info["reset_key"])
        done = state.done > 0
        kept = BRAX_KEYS + ("reset_key",)
        if self.counter is not None:
            kept += (COUNTS, COUNTS + "_length")
            counts = {k: c + (state.metrics[k] > 0) for k, c in state.info[COUNTS].items()}
            length = state.info[COUNTS + "_length"] + 1
            state = state.replace(info=dict(state.info, **{COUNTS: counts, COUNTS + "_length": length}))

        def pick(new, old):
            return jnp.where(done.reshape(done.shape + (1,) * (old.ndim - done.ndim)), new, old)

        def with_resets(state):
            fresh = self.env.reset(keys[:, 0])
            info = {k: (v if k in kept else jax.tree.map(pick, fresh.info[k], v)) for k, v in state.info.items()}
            if self.counter is not None:  # hand the finished episodes' counts over, start new ones
                jax.debug.callback(self.counter.add, done, info[COUNTS + "_length"], info[COUNTS])
                info[COUNTS] = {k: jnp.where(done, 0, c) for k, c in info[COUNTS].items()}
                info[COUNTS + "_length"] = jnp.where(done, 0, info[COUNTS + "_length"])
            return state.replace(
                pipeline_state=jax.tree.map(pick, fresh.pipeline_state, state.pipeline_state),
                obs=pick(fresh.obs, state.obs),
                info=info,
            )

        # fresh initial states are drawn only on the steps where some episode ended
        # (with fixed-length episodes, one step in episode_length)
        state = jax.lax.cond(jnp.any(done), with_resets, lambda s: s, state)
        return state.replace(info=dict(state.info, reset_key=keys[:, 1]))


def wrap_for_brax_training(
    env, episode_length: int = 1000, action_repeat: int = 1, randomization_fn=None, counter=None
):
    """Vmap, episode and fresh-key autoreset wrappers (brax's ``wrap_env_fn`` signature);
    ``counter``: a :class:`ViolationCounter` that counts the episodes' violations."""
    if randomization_fn is not None:
        raise ConfigurationError(
            "domain randomization by brax's randomization_fn is not supported by qpjax envs; "
            "their reset randomizes targets and currents"
        )
    return AutoReset(EpisodeWrapper(VmapWrapper(env), episode_length, action_repeat), counter)
