"""Render a rollout of a scripted task-space policy through the QP action layer to a GIF.

The policy is a proportional law in task space, ``a = clip(K e / scale)``, on
the pose error ``e`` the observation carries (arm: TCP twist; AUV: body twist);
the qpjax controller inside the env turns it into joint torques or thrusts. The
whole rollout runs in one jitted ``lax.scan``; frames come from MuJoCo's
offscreen renderer (``MUJOCO_GL=egl`` on a machine without a display, set by
``import qpjax`` when ``DISPLAY`` is unset; OSMesa works too with
``MUJOCO_GL=osmesa`` and ``libosmesa6``).

    python examples/render_rollout.py --env arm   # writes docs/arm_reach.gif
    python examples/render_rollout.py --env auv   # writes docs/auv_station_keeping.gif
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from PIL import Image

from qpjax import envs  # noqa: F401  (MUJOCO_GL, XLA flags)

# core env, the observation entries holding the pose error the action acts on, gain,
# camera (distance, azimuth, elevation), output file
SETTINGS = {
    "arm": ("ArmReachTwist", slice(23, 29), 4.0, (1.6, 140.0, -20.0), "arm_reach.gif"),
    "auv": ("AUVStationKeepingTwist", jnp.array([0, 1, 2, 5]), 2.0, (2.8, 120.0, -25.0), "auv_station_keeping.gif"),
}


def rollout(env_key: str, seed: int = 0, episodes: int = 2):
    name, err, gain, _, _ = SETTINGS[env_key]
    core = envs.make_core(name)
    scale = jnp.asarray(core.layer.scale)

    def episode(key):
        s = core.reset(key)

        def body(s, _):
            s = core.step(s, jnp.clip(gain * s.obs[err] / scale, -1.0, 1.0))
            return s, (s.pipeline_state.qpos, s.metrics["success_now"], s.info["target_position"])

        return jax.lax.scan(body, s, None, length=core.env.episode_steps)[1]

    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    qpos, success, target = jax.jit(jax.vmap(episode))(keys)
    return core, np.asarray(qpos), np.asarray(success), np.asarray(target)


def render(core, qpos, target, camera, every: int, size=(240, 320)):
    model = core.env.model
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, *size)
    cam = mujoco.MjvCamera()
    cam.distance, cam.azimuth, cam.elevation = camera
    frames = []
    for e in range(qpos.shape[0]):
        for k in range(0, qpos.shape[1], every):
            data.qpos[:] = qpos[e, k]
            mujoco.mj_forward(model, data)
            cam.lookat[:] = model.stat.center if model.nq == 7 else 0.0  # AUV: a fixed view, so motion shows
            renderer.update_scene(data, camera=cam)
            scn = renderer.scene
            if scn.ngeom < scn.maxgeom:  # the target, a small red sphere
                mujoco.mjv_initGeom(
                    scn.geoms[scn.ngeom],
                    mujoco.mjtGeom.mjGEOM_SPHERE,
                    np.array([0.02, 0, 0]),
                    target[e, k],
                    np.eye(3).ravel(),
                    np.array([1, 0.1, 0.1, 1.0], np.float32),
                )
                scn.ngeom += 1
            frames.append(Image.fromarray(renderer.render()))
    renderer.close()
    return frames


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", choices=sorted(SETTINGS), default="arm")
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--out", default=None, help="GIF path (default: <env>.gif in the working directory)")
    args = ap.parse_args(argv)
    print(f"compiling and running {args.episodes} episodes of {args.env} (a minute or more on a CPU)...", flush=True)
    core, qpos, success, target = rollout(args.env, episodes=args.episodes)
    _, _, _, camera, fname = SETTINGS[args.env]
    every = max(1, int(round(0.04 / core.env.control_dt)))  # 25 frames per second
    frames = render(core, qpos, target, camera, every)
    out = Path(args.out) if args.out else Path(fname)
    out.parent.mkdir(parents=True, exist_ok=True)
    frames[0].save(out, save_all=True, append_images=frames[1:], duration=40, loop=0, optimize=True)
    print(f"{out}: {len(frames)} frames; success at the last step of each episode: {success[:, -1].tolist()}")


if __name__ == "__main__":
    main()
