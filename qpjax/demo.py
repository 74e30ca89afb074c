"""Demo: a batch of shipped Panda arms reaching random poses under a 2-level controller.

Level 0: the TCP pose (position and orientation); level 1: a posture; hard
joint position, velocity and torque limits. The controller's torque command
(bias included) drives MJX's physics for one second, all arms at once in one
jitted ``lax.scan``; the tracking error is printed over time.

    python -m qpjax.demo [--batch 16] [--seconds 1.0]
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

import qpjax  # noqa: F401  (XLA flags before jax starts)
from qpjax import models, rotation, scenarios, trace_cache


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--iterations", type=int, default=20, help="interior-point iterations per level")
    args = ap.parse_args(argv)
    model = models.panda()
    _, controller = scenarios.panda_controller(
        "2L-torque", dt=float(model.opt.timestep), iterations=args.iterations, model=model
    )
    mm = controller.mjx_model
    tcp = controller.frame_index("tcp")
    steps = int(round(args.seconds / model.opt.timestep))

    # reachable targets: the TCP pose at random configurations near home; every arm starts at home
    params, data = scenarios.panda_inputs(controller, args.batch, spread=0.35, start_at_home=True)

    def one_arm(d, p):
        cmd = controller.solve(p, d)
        kin = controller.kinematics(d)
        err_p = jnp.linalg.norm(p["reach"].position_target - kin.pos[tcp])
        err_r = jnp.linalg.norm(
            rotation.log(rotation.quaternion_to_matrix(p["reach"].orientation_target) @ kin.rot[tcp].T)
        )
        return mjx.step(mm, d.replace(ctrl=cmd.joint_force)), (err_p, err_r, cmd.status)

    def rollout(d, p):
        def step(d, _):
            return jax.vmap(one_arm)(d, p)

        return jax.lax.scan(step, d, None, length=steps)[1]

    print(
        f"compiling the {steps}-step rollout of {args.batch} controlled arms (about a minute on 2 CPU cores "
        "the first time; the trace and the program are cached for the next run)...",
        flush=True,
    )
    t0 = time.perf_counter()
    key = f"qpjax.demo panda 2L-torque steps={steps} iterations={args.iterations}"
    compiled = trace_cache.jit(rollout, data, params, key=key).lower(data, params).compile()
    t1 = time.perf_counter()
    err_p, err_r, status = jax.block_until_ready(compiled(data, params))
    t2 = time.perf_counter()
    print(
        f"qpjax demo: {args.batch} Panda arms, 2-level controller (pose > posture), joint position, "
        f"velocity and torque limits, {steps} steps of {model.opt.timestep * 1e3:.0f} ms "
        f"on {jax.devices()[0].platform}"
    )
    print(
        f"trace and compile {t1 - t0:.1f} s, run {t2 - t1:.2f} s "
        f"({(t2 - t1) / (steps * args.batch) * 1e6:.0f} µs per arm-step incl. physics)"
    )
    print(
        f"{'t [s]':>6} {'pos err mean [mm]':>18} {'max [mm]':>9} {'rot err mean [rad]':>19} "
        f"{'max [rad]':>10} {'solved':>7}"
    )
    err_p, err_r, status = map(np.asarray, (err_p, err_r, status))
    for k in list(range(0, steps, max(1, steps // 10))) + [steps - 1]:
        print(
            f"{k * model.opt.timestep:6.2f} {1e3 * err_p[k].mean():18.2f} {1e3 * err_p[k].max():9.2f} "
            f"{err_r[k].mean():19.4f} {err_r[k].max():10.4f} "
            f"{np.mean(status[k] == qpjax.Status.SOLUTION_FOUND):7.0%}"
        )
    ok = err_p[-1].max() < 1e-3 and err_r[-1].max() < 1e-2
    print("every arm reached its target pose (< 1 mm, < 0.01 rad)" if ok else "some arms did not reach their target")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
