"""Gymnasium faces of the pure JAX envs.

* :class:`GymEnv` — one env, ``gymnasium.Env`` (NumPy in and out, jitted core,
  ``render_mode="rgb_array"`` through MuJoCo's offscreen renderer).
* :class:`GymVectorEnv` — a batch, ``gymnasium.vector.VectorEnv`` that keeps
  everything on the device: actions, observations, rewards and infos are JAX
  arrays and one jitted call steps the whole batch (no host round trip unless
  the caller converts). Autoreset mode ``SAME_STEP`` (declared in
  ``metadata["autoreset_mode"]``): an env that ends is reset in the same call;
  the returned observation is the new episode's first, the last one is in
  ``info["final_obs"]`` with the mask ``info["_final_obs"]``.
* :class:`TaskSpaceAction` / :class:`TaskSpaceVectorAction` — the QP action
  layer as a ``gymnasium.ActionWrapper`` / ``VectorActionWrapper`` over an env
  with raw torque or thrust actions; ``info["qp_status"]`` tells the QP's status.

Gymnasium's own ``FunctionalJaxVectorEnv`` copies to the host every step and
takes a single-array state, which is why these adapters exist.
"""

from __future__ import annotations

import atexit

import gymnasium
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from gymnasium.vector import AutoresetMode

import qpjax
from qpjax.errors import ConfigurationError, ShapeError, UsageError


def _boxes(env):
    obs = gymnasium.spaces.Box(-np.inf, np.inf, (env.observation_size,), np.float32)
    act = gymnasium.spaces.Box(-1.0, 1.0, (env.action_size,), np.float32)
    return obs, act


def _key(np_random) -> jax.Array:
    return jax.random.PRNGKey(int(np_random.integers(0, 2**31 - 1)))


class GymEnv(gymnasium.Env):
    """One env of a pure JAX core (``ArmReach``, ``AUVStationKeeping``, or a
    :class:`~qpjax.envs.action_layer.TaskSpaceEnv`) as a ``gymnasium.Env``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, core, render_mode: str | None = None, width: int = 320, height: int = 240):
        if render_mode not in (None, "rgb_array"):
            raise ConfigurationError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.core = core
        self.observation_space, self.action_space = _boxes(core)
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / core.task_env.control_dt)))
        self._reset = jax.jit(core.reset)
        self._step = jax.jit(core.step)
        self._size = (height, width)
        self._renderer = None
        self.state = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self._reset(_key(self.np_random))
        return np.asarray(self.state.obs, np.float32), self._info(self.state)

    def step(self, action):
        if self.state is None:
            raise UsageError("call reset() before step()")
        action = np.asarray(action, np.float32)
        if action.shape != self.action_space.shape:
            raise ShapeError(f"action has shape {action.shape}; expected {self.action_space.shape}")
        self.state = self._step(self.state, jnp.asarray(action))
        s = self.state
        truncated = bool(s.info["t"] >= self.core.task_env.episode_steps)
        return (np.asarray(s.obs, np.float32), float(s.reward), bool(s.done), truncated, self._info(s))

    def _info(self, s):
        info = {k: np.asarray(v) for k, v in s.metrics.items()}
        if "qp_status" in s.info:
            info["qp_status"] = int(s.info["qp_status"])
        return info

    def render(self):
        if self.render_mode != "rgb_array" or self.state is None:
            return None
        model = self.core.task_env.model
        if self._renderer is None:
            self._renderer = mujoco.Renderer(model, *self._size)
            self._data = mujoco.MjData(model)
            # closed at exit before MuJoCo's EGL display is terminated (atexit runs
            # the handlers last registered first; MuJoCo's was registered at import)
            atexit.register(self._renderer.close)
        # the state alone, recomputed by C MuJoCo (MJX's derived fields, e.g. its
        # mass-matrix layout, are not C MuJoCo's)
        ps = self.state.pipeline_state
        for field in ("qpos", "qvel", "ctrl", "mocap_pos", "mocap_quat"):
            getattr(self._data, field)[:] = np.asarray(getattr(ps, field))
        mujoco.mj_forward(model, self._data)
        self._renderer.update_scene(self._data, camera=-1)
        return self._renderer.render().copy()

    def close(self):
        if self._renderer is not None:
            atexit.unregister(self._renderer.close)
            self._renderer.close()
            self._renderer = None


class GymVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` envs of a pure JAX core, stepped in one jitted call on the device(s).

    Same-step autoreset: on a step where an episode ended, the reset (compiled at
    :meth:`reset`) draws fresh episodes and a jitted merge swaps them in, so the
    step's own program does not contain the reset and compiles faster.

    ``mesh``: a :func:`qpjax.sharding.batch_mesh` to split the batch over several
    devices; ``"auto"`` (default) uses all local devices when there are several
    and ``num_envs`` is a multiple of their number; ``None`` keeps one device.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, core, num_envs: int, mesh="auto"):
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ConfigurationError(f"num_envs must be a positive int, got {num_envs!r}")
        if isinstance(mesh, str):
            if mesh != "auto":
                raise ConfigurationError(f"mesh must be a jax.sharding.Mesh, 'auto' or None, got {mesh!r}")
            count = len(jax.local_devices())
            mesh = qpjax.sharding.batch_mesh() if count > 1 and num_envs % count == 0 else None
        self.mesh = mesh
        self.core = core
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _boxes(core)
        self.observation_space = gymnasium.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, num_envs)
        episode_steps = core.task_env.episode_steps

        def reset(keys):
            return jax.vmap(core.reset)(keys)

        def step(state, actions):
            s = jax.vmap(core.step)(state, actions)
            terminated = s.done > 0
            truncated = s.info["t"] >= episode_steps
            info = dict(s.metrics, final_obs=s.obs, _final_obs=terminated | truncated)
            if "qp_status" in s.info:
                info["qp_status"] = s.info["qp_status"]
            return s, s.reward, terminated, truncated, info

        def merge(ended, fresh, s):
            pick = lambda new, old: jnp.where(ended.reshape((-1,) + (1,) * (old.ndim - 1)), new, old)
            return jax.tree.map(pick, fresh, s)

        # the step does not trace the reset: the reset, compiled at reset(), runs
        # only on the steps where an episode ended (same-step autoreset)
        self._reset_fn = jax.jit(reset)
        self._step_fn = jax.jit(step)
        self._merge_fn = jax.jit(merge)
        self.state = None
        self._rng = None

    def reset(self, *, seed=None, options=None):
        if seed is None and self._rng is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0] >> 1)
        if seed is not None:
            self._rng = jax.random.PRNGKey(seed)
        self._rng, k = jax.random.split(self._rng)
        self.state = self._reset_fn(self._place(jax.random.split(k, self.num_envs)))
        return self.state.obs, dict(self.state.metrics)

    def _place(self, batch):
        return batch if self.mesh is None else qpjax.sharding.shard_batch(batch, self.mesh)

    def step(self, actions):
        if self.state is None:
            raise UsageError("call reset() before step()")
        actions = jnp.asarray(actions, self.state.obs.dtype)
        if actions.shape != self.action_space.shape:
            raise ShapeError(f"actions have shape {actions.shape}; expected {self.action_space.shape}")
        self._rng, k = jax.random.split(self._rng)
        s, reward, terminated, truncated, info = self._step_fn(self.state, self._place(actions))
        ended = info["_final_obs"]
        if bool(jnp.any(ended)):
            s = self._merge_fn(ended, self._reset_fn(self._place(jax.random.split(k, self.num_envs))), s)
        self.state = s
        return s.obs, reward, terminated, truncated, info


class TaskSpaceAction(gymnasium.ActionWrapper):
    """``gymnasium.ActionWrapper``: task-space actions through a QP layer
    (``qpjax.envs.ArmTwistLayer`` / ``qpjax.envs.AUVVelocityLayer``) over a :class:`GymEnv`
    with raw actions."""

    def __init__(self, env: gymnasium.Env, layer, **layer_kwargs):
        super().__init__(env)
        core = env.unwrapped.core
        self.layer = layer(core, **layer_kwargs) if isinstance(layer, type) else layer
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (self.layer.action_size,), np.float32)
        self._command = jax.jit(lambda s, a: self.layer.command(s, a))
        self._core = core
        self._status = None

    def action(self, action):
        command, cmd = self._command(self.env.unwrapped.state, jnp.asarray(action, jnp.float32))
        self._status = int(cmd.status)
        return np.asarray(self._core.raw_action(command), np.float32)

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, reward, terminated, truncated, dict(info, qp_status=self._status)


class TaskSpaceVectorAction(gymnasium.vector.VectorActionWrapper):
    """The vector counterpart of :class:`TaskSpaceAction` over a :class:`GymVectorEnv`."""

    def __init__(self, env: GymVectorEnv, layer, **layer_kwargs):
        super().__init__(env)
        core = env.unwrapped.core
        self.layer = layer(core, **layer_kwargs) if isinstance(layer, type) else layer
        self.single_action_space = gymnasium.spaces.Box(-1.0, 1.0, (self.layer.action_size,), np.float32)
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, env.num_envs)
        self._command = jax.jit(jax.vmap(lambda s, a: self.layer.command(s, a)))
        self._core = core
        self._status = None

    def actions(self, actions):
        command, cmd = self._command(self.env.unwrapped.state, jnp.asarray(actions, jnp.float32))
        self._status = cmd.status
        return self._core.raw_action(command)

    def step(self, actions):
        obs, reward, terminated, truncated, info = super().step(actions)
        return obs, reward, terminated, truncated, dict(info, qp_status=self._status)
