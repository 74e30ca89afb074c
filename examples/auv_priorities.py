"""Priorities that matter underwater: the shipped 8-thruster ROV holds depth, roll
and pitch at level 0 while level 1 asks for a surge and a yaw rate that
saturate the thrusters; level 0 is kept, level 1 gets what remains.

    python examples/auv_priorities.py [--seconds 5]
"""

import argparse

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

import qpjax  # noqa: F401  (XLA flags before jax starts)
from qpjax import constraints, models, tasks


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    model = models.load("rov8")
    model.opt.wind[:] = [0.0, 0.2, 0.0]  # a cross current
    ctrl = qpjax.AUVController(model, vehicle="hull", dt=0.02)
    ctrl.add_task("attitude", tasks.VehiclePoseTask("hull"), priority=0)  # depth, roll, pitch
    ctrl.add_task("motion", tasks.VehicleVelocityTask("hull", reference="hull"), priority=1)  # surge, yaw
    ctrl.add_task("least", tasks.LeastThrustTask(), priority=2, weight=1e-3)
    ctrl.add_constraint("limits", constraints.ThrustLimitConstraint())
    controller = ctrl.build()
    p = controller.init_params()
    # gains default to a critically damped 2 rad/s response from the vehicle's mass and inertia
    p["attitude"] = p["attitude"]._replace(
        position_target=jnp.array([0.0, 0.0, -1.0]),
        selection=jnp.array([0, 0, 1, 1, 1, 0.0]),
        stiffness=p["attitude"].stiffness * 4,
        damping=p["attitude"].damping * 2,
    )
    # far more than the thrusters can give: 3 m/s of surge and 2 rad/s of yaw, with a stiff gain
    p["motion"] = p["motion"]._replace(
        target=jnp.array([3.0, 0, 0, 0, 0, 2.0]),
        damping=p["motion"].damping * 10,
        selection=jnp.array([1, 0, 0, 0, 0, 1.0]),
    )
    mm = controller.mjx_model
    steps = int(args.seconds / 0.02)

    def control(d, _):
        cmd = controller.solve(p, d)
        d = controller.apply(d, cmd)
        d = mjx.step(mm, mjx.step(mm, d))
        return d, (d.qpos, d.qvel, cmd.thrust, cmd.status)

    d0 = controller.make_data(qpos=np.array([0, 0, -1.0, 1, 0, 0, 0]))
    print(
        f"compiling and running {steps} control steps (the first call compiles: tens of seconds on a CPU)...",
        flush=True,
    )
    qpos, qvel, f, status = map(np.asarray, jax.jit(lambda d: jax.lax.scan(control, d, None, length=steps)[1])(d0))
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    print(
        f"{'t [s]':>6} {'depth err [cm]':>15} {'roll [deg]':>11} {'pitch [deg]':>12} {'surge [m/s]':>12} "
        f"{'yaw rate [rad/s]':>17} {'saturated':>10}"
    )
    for k in list(range(0, steps, steps // 10)) + [steps - 1]:
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, qpos[k, 3:7])
        R = R.reshape(3, 3)
        roll, pitch = np.degrees(np.arctan2(R[2, 1], R[2, 2])), np.degrees(-np.arcsin(np.clip(R[2, 0], -1, 1)))
        surge = (R.T @ qvel[k, :3])[0]
        sat = np.mean((np.abs(f[k] - hi) < 1e-2) | (np.abs(f[k] - lo) < 1e-2))
        print(
            f"{(k + 1) * 0.02:6.2f} {100 * (qpos[k, 2] + 1.0):15.2f} {roll:11.2f} {pitch:12.2f} {surge:12.3f} "
            f"{qvel[k, 5]:17.3f} {sat:10.0%}"
        )
    print("status counts:", {qpjax.Status(s).name: int(np.sum(status == s)) for s in np.unique(status)})


if __name__ == "__main__":
    main()
