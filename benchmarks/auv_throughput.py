"""Throughput of the 8-thruster ROV allocation: 2 levels (pose PD on depth, roll and
pitch at level 0; body velocity at level 1) with thrust limits, float32,
``jit(vmap(controller.solve))`` over random poses and targets.

    python -m benchmarks.auv_throughput [--batches 1 1024 65536]
"""

import argparse

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import qpjax  # noqa: E402
from benchmarks.common import environment, markdown_table, save, time_jax  # noqa: E402
from qpjax import constraints, models, tasks  # noqa: E402


def rov_controller(iterations):
    model = models.load("rov8")
    ctrl = qpjax.AUVController(model, vehicle="hull", dt=0.02, options=qpjax.SolverOptions(iterations=iterations))
    ctrl.add_task("attitude", tasks.BodyPoseTask("hull"), priority=0)
    ctrl.add_task("motion", tasks.BodyVelocityTask("hull", reference="hull"), priority=1)
    ctrl.add_constraint("limits", constraints.ThrustLimitConstraint())
    return model, ctrl.build()


def batch_inputs(c, B, seed=0):
    """Random vehicle poses (roll/pitch small), attitude at level 0 (depth, roll,
    pitch), random body-velocity targets at level 1."""
    rng = np.random.default_rng(seed)
    quat = rng.normal(size=(B, 4)) * np.array([1, 0.1, 0.1, 1])
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    qpos = np.concatenate([rng.normal(size=(B, 3)), quat], axis=1)
    data = jax.vmap(lambda q: c.make_data(q))(jnp.asarray(qpos, jnp.float32))
    p = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), c.init_params())
    sel = jnp.broadcast_to(jnp.array([0, 0, 1, 1, 1, 0.0]), (B, 6))
    p["attitude"] = p["attitude"]._replace(selection=sel)
    p["motion"] = p["motion"]._replace(target=jnp.asarray(rng.normal(size=(B, 6)), jnp.float32))
    return p, data


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 16384])
    ap.add_argument("--iterations", type=int, default=20)
    args = ap.parse_args()
    model, c = rov_controller(args.iterations)
    solve = jax.jit(jax.vmap(c.solve))
    rows = []
    for B in args.batches:
        p, data = batch_inputs(c, B)
        compile_s, run_s = time_jax(solve, p, data, repeats=5)
        status = np.asarray(solve(p, data).status)
        row = dict(
            batch=B,
            compile_s=compile_s,
            run_s=run_s,
            solves_per_s=B / run_s,
            us_per_solve=run_s / B * 1e6,
            solution_found=float(np.mean(status == 0)),
            partial=float(np.mean(status == 1)),
        )
        rows.append(row)
        print(row, flush=True)
    env = environment()
    lines = [
        f"# 8-thruster ROV allocation, 2 levels + thrust limits ({env['device']}, {env['cpu_count']} CPU cores, "
        f"jax {env['versions'].get('jax')}, float32, {args.iterations} iterations a level, {env['date']})",
        "",
        *markdown_table(
            rows,
            [
                ("batch", "batch", "d"),
                ("solves/s", "solves_per_s", ".3g"),
                ("µs/solve", "us_per_solve", ".3g"),
                ("compile s", "compile_s", ".1f"),
                ("all levels solved", "solution_found", ".3f"),
                ("partial", "partial", ".3f"),
            ],
        ),
    ]
    save("auv_throughput", {"environment": env, "results": rows}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
