"""Throughput of the 2-level Panda velocity controller, beside MJX's own costs.

Controller (float32): TCP pose at level 0, posture at level 1, joint position
and velocity limits; ``jit(vmap(controller.solve))`` over random states and
targets. Beside it, on the same batch: the controller's MJX kinematics alone,
and one ``mjx.step`` of the same model (the physics a training loop pays for
anyway), so that controller cost / physics cost can be read off.

    python -m benchmarks.controller_throughput [--batches 1 64 1024 16384]
"""

import argparse

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402

import qpjax  # noqa: E402
from benchmarks.common import environment, save, time_jax  # noqa: E402
from qpjax import constraints, models, tasks  # noqa: E402


def panda_controller(iterations):
    model = models.panda()
    ctrl = qpjax.KinematicTreeController(model, dt=0.01, options=qpjax.SolverOptions(iterations=iterations))
    ctrl.add_task("reach", tasks.BodyPoseTask("tcp"), priority=0)
    ctrl.add_task("posture", tasks.JointPositionTask(), priority=1, weight=0.1)
    ctrl.add_constraint("position", constraints.JointPositionConstraint())
    ctrl.add_constraint("velocity", constraints.JointVelocityConstraint())
    return model, ctrl.build()


def batch_inputs(model, controller, B, seed=0):
    rng = np.random.default_rng(seed)
    q = model.key_qpos[0] + rng.uniform(-0.3, 0.3, size=(B, model.nq))
    params = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), controller.init_params())
    pos = np.array([0.45, 0.0, 0.45]) + rng.uniform(-0.1, 0.1, size=(B, 3))
    params["reach"] = params["reach"]._replace(position_target=jnp.asarray(pos, jnp.float32))
    data = jax.vmap(lambda qq: controller.make_data(qq))(jnp.asarray(q, jnp.float32))
    return params, data


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 16384])
    ap.add_argument("--iterations", type=int, default=20)
    args = ap.parse_args()
    model, controller = panda_controller(args.iterations)
    mm = controller.mjx_model
    solve = jax.jit(jax.vmap(controller.solve))
    kin = jax.jit(jax.vmap(controller.kinematics))
    step = jax.jit(jax.vmap(lambda d: mjx.step(mm, d)))
    rows = []
    for B in args.batches:
        params, data = batch_inputs(model, controller, B)
        c_s, r_s = time_jax(solve, params, data, repeats=5)
        status = np.asarray(solve(params, data).status)
        _, k_s = time_jax(kin, data, repeats=5)
        _, p_s = time_jax(step, data, repeats=5)
        row = dict(
            batch=B,
            compile_s=c_s,
            solve_s=r_s,
            solves_per_s=B / r_s,
            us_per_solve=r_s / B * 1e6,
            kinematics_s=k_s,
            physics_step_s=p_s,
            controller_over_physics=r_s / p_s,
            solved_fraction=float(np.mean(status == 0)),
        )
        rows.append(row)
        print(row, flush=True)
    env = environment()
    lines = [
        f"# 2-level Panda velocity controller ({env['device']}, {env['cpu_count']} CPU cores, "
        f"jax {env['versions'].get('jax')}, float32, {args.iterations} iterations a level, {env['date']})",
        "",
        "| batch | solves/s | µs/solve | compile s | MJX kinematics s | mjx.step s | controller/step | solved |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['batch']} | {r['solves_per_s']:.3g} | {r['us_per_solve']:.3g} | {r['compile_s']:.1f} | "
            f"{r['kinematics_s']:.3g} | {r['physics_step_s']:.3g} | {r['controller_over_physics']:.2f} | "
            f"{r['solved_fraction']:.3f} |"
        )
    save("controller_throughput", {"environment": env, "results": rows}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
