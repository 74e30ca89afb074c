"""What both env cores share: the :class:`TaskEnv` base (raw actions as scaled
commands, the hook the QP action layer steps through), the control period in
physics steps, the end of a step (safe terminal on non-finite physics,
success metrics, the new state) and the hard-limit violations a step reports.

**Violations** (:data:`VIOLATIONS`): per step, a metric that is 1 when the step
broke a hard limit and 0 otherwise, for training to count
(``qpjax.envs.brax_training``):

* ``"saturation"``: the command was clipped: a raw action outside ``[−1, 1]``
  (or non-finite), or a command beyond the actuators' ``ctrlrange``, which
  MuJoCo clamps (by more than 1e-6 of the range).
* ``"range_violation"`` (arms): a limited joint beyond its range by more than
  :data:`POSITION_TOLERANCE` at the step's end.
* ``"velocity_violation"`` (arms with a ``velocity_limit``): a joint faster
  than its limit by more than :data:`VELOCITY_TOLERANCE` of it at the step's end.
* ``"contact"`` (arms among obstacles): a link inside an obstacle.
"""

from __future__ import annotations

import jax.numpy as jnp

from qpjax.errors import ConfigurationError

# the per-step hard-limit violations an env may report (module docstring)
VIOLATIONS = ("saturation", "range_violation", "velocity_violation", "contact")
POSITION_TOLERANCE = 1e-3  # rad (m), past a joint's range
VELOCITY_TOLERANCE = 1e-2  # of the joint's velocity limit


class TaskEnv:
    """Base of the env cores (brax / MuJoCo Playground form: ``reset(rng) -> EnvState``,
    ``step(state, action) -> EnvState``; jit and vmap them).

    A raw action ``a ∈ [-1, 1]^nu`` is the command ``clip(a) ⊙ action_scale`` in
    physical units (N·m, N), applied by :meth:`step_command`, which is also the
    hook through which :class:`qpjax.envs.TaskSpaceEnv` applies a QP layer's command.
    Subclasses set ``model``, ``control_dt``, ``episode_steps``,
    ``action_scale`` and define ``reset``, ``step_command`` and
    ``observation_size``."""

    backend = "mjx"

    @property
    def action_size(self) -> int:
        return self.model.nu

    @property
    def unwrapped(self):
        return self

    @property
    def task_env(self) -> TaskEnv:
        """The task env itself (a :class:`qpjax.envs.TaskSpaceEnv` returns the one it wraps)."""
        return self

    def step(self, state, action):
        s = self.step_command(state, clip_action(action) * self.action_scale)
        clipped = jnp.any(~(jnp.abs(action) <= 1.0)).astype(s.reward.dtype)  # outside [-1, 1], or NaN
        return s.replace(metrics=dict(s.metrics, saturation=jnp.maximum(s.metrics["saturation"], clipped)))

    def step_command(self, state, command):
        """Step with ``command`` in physical units (N·m or N, clamped by MuJoCo)."""
        raise NotImplementedError

    def raw_action(self, command):
        """The raw action that makes :meth:`step` apply ``command``."""
        return command / self.action_scale


def control_steps(model, control_dt: float, episode_seconds: float) -> tuple[int, int]:
    """``(physics steps per control step, control steps per episode)``; raises if
    ``control_dt`` is not a multiple of the model's timestep."""
    n_substeps = int(round(control_dt / model.opt.timestep))
    if n_substeps < 1 or abs(n_substeps * model.opt.timestep - control_dt) > 1e-9:
        raise ConfigurationError(
            f"control_dt={control_dt} is not a multiple of the model's timestep {model.opt.timestep}"
        )
    return n_substeps, int(round(episode_seconds / control_dt))


def violation_metrics(metrics: dict) -> dict:
    """The :data:`VIOLATIONS` among a step's ``metrics`` (those the env reports)."""
    return {k: metrics[k] for k in VIOLATIONS if k in metrics}


# a command past its range by more than this fraction of it counts as saturated
SATURATION_SLACK = 1e-6


def saturated(command, low, high):
    """1.0 where some entry of ``command`` lies beyond ``[low, high]`` by more than
    :data:`SATURATION_SLACK` of the range (MuJoCo clamps it), else 0.0."""
    slack = SATURATION_SLACK * (high - low)
    return jnp.any((command < low - slack) | (command > high + slack)).astype(command.dtype)


def clip_action(action):
    """The action clipped to ``[−1, 1]``; a non-finite entry (NaN from a diverged
    policy) is 0."""
    return jnp.clip(jnp.where(jnp.isfinite(action), action, 0.0), -1.0, 1.0)


def finish_step(state, data, info, obs, reward, ep, er, success, episode_steps):
    """The stepped state. A diverged physics state ends the episode (``done``) with a
    finite observation (zeros), reward (−10) and metrics (zero errors, no
    success); ``metrics["success"]`` is the
    success at the episode's last step (0 before it), ``success_now`` the running one."""
    finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
    obs = jnp.where(finite, obs, 0.0)
    reward = jnp.where(finite, reward, -10.0)
    ep, er = jnp.where(finite, ep, 0.0), jnp.where(finite, er, 0.0)  # metrics stay finite; done says why
    success = jnp.where(finite, success, 0.0)
    last = info["t"] >= episode_steps
    metrics = dict(
        state.metrics,
        position_error=ep,
        orientation_error=er,
        success=jnp.where(last, success, 0.0),
        success_now=success,
    )
    return state.replace(
        pipeline_state=data, obs=obs, reward=reward, done=(~finite).astype(reward.dtype), metrics=metrics, info=info
    )
