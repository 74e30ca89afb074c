"""qpjax's controllers beside the peers a user would pick instead, in one run on one machine.

Problem (issue 6): the Panda velocity controller, TCP pose task at level 0,
posture at level 1, joint position and velocity limits, control period 10 ms,
random states and reachable targets near the home pose.

qpjax (``jit(vmap(controller.solve))``, float32, 20 IPM iterations a level):

* ``qpjax-1L``: pose and posture weighted on one level (what mink can express);
* ``qpjax-2L``: pose > posture (the reference problem);
* ``qpjax-3L``: position > orientation > posture;
* ``qpjax-2L-torque``: pose > posture with joint-force variables, dynamics
  consistency and torque limits (velocity and force outputs);
* ``qpjax-2L fwd+bwd``: ``grad`` of a scalar of the command w.r.t. the targets;
* ``qpjax-2L (qpax backend)``: the same controller with qpax as the level
  solver (``SolverOptions(backend="qpax")``), the measurement behind the default;
* ``AUV-2L``: the 8-thruster ROV, attitude (depth, roll, pitch) > body velocity, thrust limits.

Beside them, same run:

* ``mjx.step``: one physics step of the Panda at the same batch (the ratio);
* ``qpax 1 QP`` and ``qpjax.solver.ipm 1 QP``: each solver alone on one QP of the
  level's size (n = 7, 28 inequality rows, 20 iterations), batched;
* CPU only, one environment at a time in a Python loop: ``mink`` (one weighted
  level, DAQP) and the ``seed loop`` — C MuJoCo for the Jacobian, numpy for the
  level QPs, DAQP level by level, level 0 frozen with equality rows — which is
  what a user of the C++ seed writes today. DAQP's Python API exposes no
  hierarchical solve (``daqp.solve``, ``daqp.minrep`` only), so there is no
  native-hierarchy row.

    python -m benchmarks.peers [--batches 1 64 1024 16384] [--skip-cpu-peers]

Writes ``benchmarks/results/peers_{cpu|gpu}.json`` and ``.md``; ``benchmarks/plot.py``
draws the log-log plots from them. The last section gives the floor of one
2-level solve: XLA's own FLOP and byte counts of the compiled batch against the
matmul and copy rates measured in the same run.
"""

from __future__ import annotations

import argparse

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402

from benchmarks.common import (  # noqa: E402
    THROUGHPUT_COLUMNS,
    environment,
    markdown_table,
    save,
    throughput_row,
    time_jax,
    time_python,
)
from qpjax import scenarios  # noqa: E402
from qpjax.scenarios import panda_controller  # noqa: E402

DT = 0.01
ITERATIONS = 20


def batched_inputs(model, controller, B, dtype=jnp.float32):
    """``scenarios.panda_inputs``: configurations near home, reachable TCP targets."""
    return scenarios.panda_inputs(controller, B, dtype=dtype)


def random_states(model, B, seed=0):
    """``scenarios.panda_states`` (the same states and targets as :func:`batched_inputs`), for the CPU peers."""
    return scenarios.panda_states(model, B, seed=seed)


def qpjax_rows(name, model, controller, batches, grad=False):
    """``jit(vmap(controller.solve))`` at each batch; with ``grad``, also ``grad`` of the
    batch's ``Σ q̇²`` w.r.t. the params (fwd+bwd / fwd)."""
    solve = jax.jit(jax.vmap(controller.solve))
    fwd_bwd = jax.jit(jax.grad(lambda p, d: jnp.sum(jax.vmap(controller.solve)(p, d).joint_velocity ** 2)))
    rows = []
    for B in batches:
        params, data = batched_inputs(model, controller, B)
        row = throughput_row(name, solve, params, data, batch=B)
        if grad:
            gc_s, g_s = time_jax(fwd_bwd, params, data, repeats=5)
            row.update(grad_compile_s=gc_s, grad_run_s=g_s, fwd_bwd_over_fwd=g_s / row["run_s"])
        rows.append(row)
    return rows


def data_only_rows(name, controller, fn, batches):
    """Time ``fn(data)`` batched (no params): MJX kinematics alone, or one physics step."""
    f = jax.jit(jax.vmap(fn))
    return [throughput_row(name, f, batched_inputs(controller.model, controller, B)[1], batch=B) for B in batches]


def ipm_flops(n, m, levels, iterations):
    """FLOPs of the fixed-iteration interior point on ``levels`` QPs of ``n``
    variables and ``m`` inequality rows, per iteration and level: the reduced
    KKT matrix ``Q + Gᵀ diag(z/s) G`` (2 m n²), its Cholesky (n³/3), predictor
    and corrector solves (2 · (2 n² + 4 m n)) and the elementwise updates and
    line search (≈ 20 m)."""
    return levels * iterations * (2 * m * n * n + n**3 / 3 + 2 * (2 * n * n + 4 * m * n) + 20 * m)


def floor(controller, B):
    """The physical floor of one 2-level solve, against the device's measured rates.

    Work: the interior point's FLOPs (:func:`ipm_flops`, n = 7, m = 28, 2 levels,
    20 iterations) plus XLA's count of the rest of the compiled batch (kinematics,
    projector, assembly; XLA counts a while loop's body once, so its count is the
    rest plus one iteration a level). Memory: the bytes a solve must read and
    write at least (its inputs, ``qpos``/``qvel`` and the params, and its outputs).
    Rates: an f32 matmul at full precision and a 256 MiB elementwise copy, timed here.
    """
    params, data = batched_inputs(controller.model, controller, B)
    compiled = jax.jit(jax.vmap(controller.solve)).lower(params, data).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    xla_flops = float(cost.get("flops", 0.0)) / B
    flops = ipm_flops(7, 28, 2, ITERATIONS) + xla_flops
    io = sum(a.size * a.dtype.itemsize for a in jax.tree.leaves(params)) + (data.qpos.nbytes + data.qvel.nbytes)
    out_bytes = sum(a.size * a.dtype.itemsize for a in jax.tree.leaves(compiled(params, data)))
    nbytes = (io + out_bytes) / B
    n = 4096
    a = jnp.ones((n, n), jnp.float32)
    mm = jax.jit(lambda x: jnp.matmul(x, x, precision="highest"))
    _, t_mm = time_jax(mm, a, repeats=5)
    flop_rate = 2 * n**3 / t_mm
    big = jnp.ones((64 * 1024 * 1024,), jnp.float32)  # 256 MiB
    cp = jax.jit(lambda x: x * 2.0)
    _, t_cp = time_jax(cp, big, repeats=5)
    bandwidth = 2 * big.nbytes / t_cp
    out = dict(
        batch=B,
        flops_per_solve=flops,
        ipm_flops_per_solve=ipm_flops(7, 28, 2, ITERATIONS),
        xla_flops_outside_loops=xla_flops,
        xla_bytes_accessed_per_solve=float(cost.get("bytes accessed", 0)) / B,
        bytes_per_solve=nbytes,
        matmul_flops_per_s=flop_rate,
        copy_bytes_per_s=bandwidth,
        compute_floor_solves_per_s=flop_rate / flops,
        memory_floor_solves_per_s=bandwidth / nbytes,
    )
    out["floor_solves_per_s"] = min(out["compute_floor_solves_per_s"], out["memory_floor_solves_per_s"])
    print(out, flush=True)
    return out


def qp_alone_rows(batches):
    """One n = 7, 28-row QP per problem, fixed iterations, as qpjax runs it: qpax
    alone (the floor of qpjax's overhead around qpax) and qpjax's own
    :mod:`qpjax.solver.ipm` alone (the same algorithm, unrolled)."""
    import qpax

    from qpjax.solver import ipm

    n, m = 7, 28
    rng = np.random.default_rng(0)

    def problems(B):
        J = rng.normal(size=(B, 6, n)).astype(np.float32)
        Q = np.einsum("bki,bkj->bij", J, J) + 1e-3 * np.eye(n, dtype=np.float32)
        q = rng.normal(size=(B, n)).astype(np.float32)
        eye = np.eye(n, dtype=np.float32)
        G = np.broadcast_to(np.concatenate([eye, -eye, eye, -eye]), (B, m, n))
        h = rng.uniform(0.1, 2.0, size=(B, m)).astype(np.float32)
        return map(jnp.asarray, (Q, q, G, h))

    solvers = {
        "qpax 1 QP": lambda Q, q, G, h: qpax.solve_qp(
            Q, q, jnp.zeros((0, n), Q.dtype), jnp.zeros((0,), Q.dtype), G, h, solver_tol=0.0, max_iter=ITERATIONS
        )[0],
        "qpjax.solver.ipm 1 QP": lambda Q, q, G, h: ipm.solve(Q, q, G, h, ITERATIONS).x,
    }
    rows = []
    for name, fn in solvers.items():
        solve = jax.jit(jax.vmap(fn))
        for B in batches:
            args = tuple(problems(B))
            c_s, r_s = time_jax(solve, *args, repeats=5)
            rows.append(
                dict(system=name, batch=B, compile_s=c_s, run_s=r_s, solves_per_s=B / r_s, us_per_solve=r_s / B * 1e6)
            )
            print(rows[-1], flush=True)
    return rows


def mink_row(model, count=200):
    """mink: one weighted level (FrameTask + PostureTask), configuration and velocity
    limits, DAQP; one environment at a time."""
    import mink

    q, pos, quat = random_states(model, count)
    cfg = mink.Configuration(model)
    frame = mink.FrameTask("tcp", "site", position_cost=1.0, orientation_cost=1.0)
    posture = mink.PostureTask(model, cost=0.1)
    posture.set_target(model.key_qpos[0])
    vmax = np.asarray(model.numeric("velocity_limit").data)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    limits = [mink.ConfigurationLimit(model), mink.VelocityLimit(model, dict(zip(names, vmax)))]
    targets = [mink.SE3.from_rotation_and_translation(mink.SO3(quat[i]), pos[i]) for i in range(count)]
    out = np.zeros((count, model.nv))

    def run():
        for i in range(count):
            cfg.update(q[i])
            frame.set_target(targets[i])
            out[i] = mink.solve_ik(cfg, [frame, posture], DT, solver="daqp", damping=1e-6, limits=limits)

    t = time_python(run, repeats=3)
    row = dict(
        system="mink (1 level, CPU loop)",
        batch=1,
        problems=count,
        run_s=t / count,
        solves_per_s=count / t,
        us_per_solve=t / count * 1e6,
    )
    print(row, flush=True)
    return row


def seed_loop_row(model, count=200):
    """The seed's way: C MuJoCo Jacobian, numpy, DAQP level by level (level 0 frozen by equalities)."""
    import daqp

    q, pos, quat = random_states(model, count)
    d = mujoco.MjData(model)
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    n = model.nv
    vmax = np.asarray(model.numeric("velocity_limit").data)
    lo_q, hi_q = model.jnt_range[:, 0], model.jnt_range[:, 1]
    jacp, jacr = np.zeros((3, n)), np.zeros((3, n))
    quat_cur, quat_err, w = np.zeros(4), np.zeros(4), np.zeros(3)
    gain, eps = 10.0, 1e-6
    empty = np.zeros((0, n))
    bounds_sense = np.zeros(n, np.int32)
    sense1 = np.concatenate([bounds_sense, np.full(6, 5, np.int32)])
    q_home = model.key_qpos[0].copy()
    out = np.zeros((count, n))
    ok = np.zeros(count, bool)

    def run():
        for i in range(count):
            d.qpos[:] = q[i]
            mujoco.mj_kinematics(model, d)
            mujoco.mj_comPos(model, d)
            mujoco.mj_jacSite(model, d, jacp, jacr, site)
            J = np.vstack([jacp, jacr])
            mujoco.mju_mat2Quat(quat_cur, d.site_xmat[site])
            mujoco.mju_negQuat(quat_err, quat_cur)
            mujoco.mju_mulQuat(quat_err, quat[i], quat_err)
            mujoco.mju_quat2Vel(w, quat_err, 1.0)
            v_star = gain * np.concatenate([pos[i] - d.site_xpos[site], w])
            hi = np.minimum(vmax, (hi_q - q[i]) / DT)
            lo = np.maximum(-vmax, (lo_q - q[i]) / DT)
            H0 = J.T @ J
            H0[np.diag_indices(n)] += np.where(np.diag(H0) < eps, eps, 0.0)
            x0, _, e0, _ = daqp.solve(H0, -J.T @ v_star, empty, hi.copy(), lo.copy(), bounds_sense)
            Jx = J @ x0
            H1 = np.eye(n)
            f1 = -gain * (q_home - q[i])
            x1, _, e1, _ = daqp.solve(H1, f1, J, np.concatenate([hi, Jx]), np.concatenate([lo, Jx]), sense1)
            out[i] = x1
            ok[i] = e0 == 1 and e1 == 1

    t = time_python(run, repeats=3)
    row = dict(
        system="seed loop (C MuJoCo + numpy + DAQP, 2 levels)",
        batch=1,
        problems=count,
        run_s=t / count,
        solves_per_s=count / t,
        us_per_solve=t / count * 1e6,
        solved_fraction=float(ok.mean()),
    )
    print(row, flush=True)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="+", default=None)
    ap.add_argument("--skip-cpu-peers", action="store_true")
    args = ap.parse_args(argv)
    gpu = jax.devices()[0].platform == "gpu"
    batches = args.batches or ([1, 1024, 16384, 65536] if gpu else [1, 64, 1024, 16384])
    small = [b for b in batches if b <= 1024] if not gpu else batches
    rows = []
    env = environment()

    def flush(fl=None):  # saved after every system: a run stopped at a time limit keeps what it measured
        save(
            "peers",
            {"environment": env, "iterations": ITERATIONS, "results": rows, "floor": fl},
            table(rows, env, fl),
            quiet=fl is None,
        )

    model, c2 = panda_controller("2L")
    rows += qpjax_rows("qpjax-2L", model, c2, batches, grad=True)
    flush()
    _, c2_qpax = panda_controller("2L", backend="qpax")
    rows += qpjax_rows("qpjax-2L (qpax backend)", model, c2_qpax, batches)
    flush()
    rows += data_only_rows("mjx.step", c2, lambda d: mjx.step(c2.mjx_model, d), batches)
    rows += qp_alone_rows(batches)
    flush()
    _, auv = scenarios.rov_controller(iterations=ITERATIONS)
    solve = jax.jit(jax.vmap(auv.solve))
    rows += [throughput_row("AUV-2L", solve, *scenarios.rov_inputs(auv, B), batch=B) for B in batches]
    flush()
    for levels in ("1L", "3L", "2L-torque"):
        _, c = panda_controller(levels)
        rows += qpjax_rows(f"qpjax-{levels}", model, c, small)
        flush()
    # the controller's MJX kinematics alone (frames, Jacobians): the part of a solve that is not QP
    rows += data_only_rows("qpjax-2L kinematics only", c2, c2.kinematics, batches)
    if not gpu and not args.skip_cpu_peers:
        rows.append(mink_row(model))
        rows.append(seed_loop_row(model))
    flush()
    flush(floor(c2, batches[-1]))


def table(rows, env, fl):
    lines = [
        f"# qpjax and its peers ({env['device']}, {env['cpu_count']} CPU cores, jax {env['versions'].get('jax')}, "
        f"{env['date']})",
        "",
        f"Panda velocity controller, dt = {DT} s, float32, {ITERATIONS} IPM iterations a level "
        "(peers float64). µs per solve per environment; fwd+bwd/fwd for the 2-level controller.",
        "",
        *markdown_table(
            rows,
            THROUGHPUT_COLUMNS
            + [
                ("solved", "solved_fraction", ".3f"),
                ("partial", "partial_fraction", ".3f"),
                ("fwd+bwd / fwd", "fwd_bwd_over_fwd", ".2f"),
            ],
        ),
    ]
    if fl is None:
        return "\n".join(lines).replace("nan", "–") + "\n"
    measured = max(r["solves_per_s"] for r in rows if r["system"] == "qpjax-2L" and r["batch"] == fl["batch"])
    lines += [
        "",
        f"Floor of the 2-level solve at batch {fl['batch']} (`peers.floor`: interior-point FLOPs counted, "
        "the rest by XLA; least memory traffic = inputs + outputs; rates measured here: f32 matmul at full "
        "precision, a 256 MiB elementwise copy):",
        "",
        f"- {fl['flops_per_solve']:.3g} FLOP ({fl['ipm_flops_per_solve']:.3g} in the interior point) and "
        f"{fl['bytes_per_solve']:.3g} bytes in and out per solve; XLA's compiled batch moves "
        f"{fl['xla_bytes_accessed_per_solve']:.3g} bytes per solve counting each loop body once",
        f"- {fl['matmul_flops_per_s']:.3g} FLOP/s, {fl['copy_bytes_per_s']:.3g} B/s → compute floor "
        f"{fl['compute_floor_solves_per_s']:.3g} solves/s, memory floor {fl['memory_floor_solves_per_s']:.3g} "
        "solves/s",
        f"- measured {measured:.3g} solves/s = {measured / fl['floor_solves_per_s']:.1%} of the floor",
    ]
    return "\n".join(lines).replace("nan", "–") + "\n"


if __name__ == "__main__":
    main()
