"""Differentiable tuning: optimise a controller's gains and weights with optax by
backpropagating through an MJX rollout of the controlled arm.

The TCP follows a circle (radius 5 cm, one turn in ``--seconds``) under a
2-level controller: level 0 the TCP position (``BodyPositionTask``: gain ``k``
and a feed-forward ``α · ṗ*``, the target-shaping parameter), level 1 a
posture (weight ``w``, gain ``k_q``); hard joint position, velocity and torque
limits. The torque command (bias included) drives MJX for the whole rollout;
the cost is the mean squared tracking error plus a small torque cost::

    J(θ) = mean_t ‖p*(t) − p(t)‖² / (1 cm)² + 1e-4 · mean_t ‖τ(t) / τ_max‖²,
    θ = (log k, log w, log k_q, α)

``jax.grad`` of ``J`` goes through every QP of the hierarchy at every control
step and through the physics; Adam follows it.

    python examples/tune_gains.py [--model panda] [--steps 40] [--seconds 1.0]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

import qpjax  # noqa: F401  (XLA flags before jax starts)
from qpjax import constraints, models, tasks

SITES = {"panda": "tcp", "arm3": "tip"}


class Setup:
    """A controlled arm and the circle it tracks (static structure)."""

    def __init__(self, model_name="panda", seconds=1.0, control_dt=0.01, radius=0.05):
        self.model = models.load(model_name)
        # one constraint-solver iteration: MJX's solver is then a fixed computation that
        # reverse mode can go through (its while loop is not); the QP keeps the joints
        # inside their limits, so the physics' limit constraints are rarely active
        self.model.opt.iterations = 1
        self.model.opt.ls_iterations = 4
        site = SITES[model_name]
        self.substeps = int(round(control_dt / self.model.opt.timestep))
        ctrl = qpjax.KinematicTreeController(
            self.model, dt=control_dt, force_output=True, include_bias_force_in_command=True
        )
        ctrl.add_task("track", tasks.BodyPositionTask(site), priority=0)
        ctrl.add_task("posture", tasks.JointPositionTask(), priority=1)
        ctrl.add_constraint("position", constraints.JointPositionConstraint())
        ctrl.add_constraint("velocity", constraints.JointVelocityConstraint())
        ctrl.add_constraint("torque", constraints.JointForceConstraint())
        self.controller = ctrl.build()
        self.q0 = np.asarray(self.model.key_qpos[0])
        d = mujoco.MjData(self.model)
        d.qpos[:] = self.q0
        mujoco.mj_kinematics(self.model, d)
        sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, site)
        self.centre = d.site_xpos[sid].copy()
        self.site = self.controller.frames.index(self.controller.ctx.frames[site])
        self.steps = int(round(seconds / control_dt))
        self.control_dt, self.radius = control_dt, radius
        self.omega = 2 * np.pi / seconds
        self.torque_max = np.asarray(self.model.actuator_ctrlrange[:, 1])

    def circle(self, t):
        """Target position and velocity at time ``t`` (circle in the y-z plane, starting at the centre's side)."""
        c, s = jnp.cos(self.omega * t), jnp.sin(self.omega * t)
        p = self.centre + self.radius * jnp.stack([0.0 * c, s, 1.0 - c])
        v = self.radius * self.omega * jnp.stack([0.0 * c, c, s])
        return p, v


def initial_theta():
    """``(log k, log w, log k_q, α)`` at the controller's defaults and no feed-forward."""
    return jnp.array([np.log(10.0), 0.0, np.log(10.0), 0.0])


def rollout_cost(theta, setup: Setup):
    """``J(θ)`` of the module docstring: one MJX rollout, differentiable in ``θ``."""
    ctl = setup.controller
    dtype = theta.dtype
    p0 = ctl.init_params(dtype)
    p0["posture"] = p0["posture"]._replace(target=jnp.asarray(setup.q0, dtype))
    data = ctl.make_data(setup.q0)
    data = jax.tree.map(lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, data)
    mm = ctl.mjx_model

    def control(d, k):
        t = (k + 1) * setup.control_dt
        target, velocity = setup.circle(t)
        p = dict(p0)
        p["track"] = p["track"]._replace(target=target, gain=jnp.exp(theta[0]), feedforward=theta[3] * velocity)
        p["posture"] = p["posture"]._replace(weight=jnp.exp(theta[1]), gain=jnp.exp(theta[2]))
        cmd = ctl.solve(p, d)
        d = d.replace(ctrl=cmd.joint_force)
        d = jax.lax.fori_loop(0, setup.substeps, lambda _, x: mjx.step(mm, x), d)
        err = target - ctl.kinematics(d).pos[setup.site]
        effort = jnp.sum((cmd.joint_force / setup.torque_max) ** 2)
        return d, (jnp.sum(err**2), effort)

    _, (err2, effort) = jax.lax.scan(control, data, jnp.arange(setup.steps))
    return jnp.mean(err2) / 0.01**2 + 1e-4 * jnp.mean(effort)


def main(argv=None):
    import optax

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="panda", choices=sorted(SITES))
    ap.add_argument("--steps", type=int, default=40, help="Adam steps")
    ap.add_argument("--seconds", type=float, default=1.0, help="rollout length (one turn of the circle)")
    ap.add_argument("--lr", type=float, default=0.1)
    ap.add_argument("--out", default="tune_gains_out", help="directory for the JSON and PNG (created)")
    args = ap.parse_args(argv)
    setup = Setup(args.model, args.seconds)
    value_and_grad = jax.jit(jax.value_and_grad(lambda th: rollout_cost(th, setup)))
    opt = optax.adam(args.lr)
    theta = initial_theta()
    state = opt.init(theta)
    print("compiling the rollout's gradient (minutes on a CPU)...", flush=True)
    t0 = time.perf_counter()
    cost, g = jax.block_until_ready(value_and_grad(theta))
    print(f"compile + first step {time.perf_counter() - t0:.1f} s on {jax.devices()[0].platform}")
    history = []
    from tqdm import tqdm

    for it in tqdm(range(args.steps), desc="tuning"):
        cost, g = value_and_grad(theta)
        history.append({"step": it, "cost": float(cost), "theta": np.asarray(theta).tolist()})
        updates, state = opt.update(g, state)
        theta = optax.apply_updates(theta, updates)
    final = float(value_and_grad(theta)[0])
    wall = time.perf_counter() - t0
    k, w, kq, alpha = np.asarray(theta)
    print(
        f"cost {history[0]['cost']:.3f} -> {final:.3f} ({final / history[0]['cost']:.1%}); "
        f"k = {np.exp(k):.1f} 1/s, w = {np.exp(w):.3f}, k_q = {np.exp(kq):.2f} 1/s, α = {alpha:.2f}"
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    record = {
        "model": args.model,
        "device": jax.devices()[0].device_kind,
        "rollout_steps": setup.steps,
        "adam_steps": args.steps,
        "initial_cost": history[0]["cost"],
        "final_cost": final,
        "theta_final": np.asarray(theta).tolist(),
        "wall_s": wall,
        "history": history,
    }
    (out / f"tune_gains_{args.model}.json").write_text(json.dumps(record, indent=1))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.semilogy([h["cost"] for h in history] + [final])
        ax.set_xlabel("Adam step")
        ax.set_ylabel("tracking cost J")
        ax.set_title(f"gradient through {setup.steps} QP hierarchies + MJX ({args.model})")
        fig.tight_layout()
        fig.savefig(out / f"tune_gains_{args.model}.png", dpi=120)
    except ImportError:
        pass
    return 0 if final < history[0]["cost"] else 1


if __name__ == "__main__":
    sys.exit(main())
