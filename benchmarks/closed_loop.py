"""Closed loop: the README's Panda controller driving a batch of arms to random
reachable poses, ``q ← q + dt·v`` for a number of ticks, beside mink on the same
states, targets, limits and gains.

* qpjax: TCP pose (level 0, gain 10/s) over posture (level 1, weight 0.1, gain
  10/s, home), joint position and velocity limits (``qpjax.scenarios``, form
  ``"2L"``), float32, the whole batch in one jitted ``lax.scan``.
* mink 1.3 (float64, DAQP, one arm at a time): ``FrameTask`` (position and
  orientation cost 1) and ``PostureTask`` (cost 0.1, home; and 1e-4, where
  its pull on the TCP is below 1 mm) on one weighted level (mink has no
  hierarchy), with mink's gain ``α = K dt = 0.1`` (its task error is corrected by
  ``α`` a step), ``ConfigurationLimit`` (gain 1: the next position stays in
  range, as qpjax's) and ``VelocityLimit`` at the model's velocity limits.

Start states: every joint uniform over its range; targets: the TCP pose at
another such configuration (C MuJoCo's forward kinematics). Reported: arms
within 1 mm and 1e-2 rad of their target at the end, arms *stuck* (their
command zero on each of the last 50 ticks while more than 1 mm away), the
worst joint-limit and velocity-limit excess over the run, and for qpjax the
statuses over all ticks (``uncertified``: no level certified, level 0's iterate
within every row sent). Errors are measured with C MuJoCo.

    python -m benchmarks.closed_loop                 # 512 arms, 300 ticks
    python -m benchmarks.closed_loop --arms 64 --ticks 100 --quick

Results: ``benchmarks/results/closed_loop_<device>.{json,md}``.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from benchmarks.common import environment, markdown_table, save, status_lines
from qpjax.scenarios import panda_controller, reachable_poses

DT = 0.01
GAIN = 10.0  # 1/s, qpjax's default for the pose and posture tasks
POSTURE_WEIGHT = 0.1
STUCK_TICKS = 50


def draw(model: mujoco.MjModel, arms: int, seed: int):
    """``(q0 (B, nq), target positions (B, 3), target quaternions (B, 4))``."""
    rng = np.random.default_rng(seed)
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    q0 = rng.uniform(lo, hi, size=(arms, model.nq))
    pos, quat = reachable_poses(model, rng.uniform(lo, hi, size=(arms, model.nq)))
    return q0, pos, quat


def errors(model: mujoco.MjModel, q: np.ndarray, pos: np.ndarray, quat: np.ndarray):
    """``(position error (B,) m, orientation error (B,) rad)`` of the TCP at ``q`` (C MuJoCo)."""
    p, r = reachable_poses(model, q)
    dq = np.zeros(3)
    ang = np.zeros(len(q))
    for i in range(len(q)):
        conj = np.array([r[i, 0], -r[i, 1], -r[i, 2], -r[i, 3]])
        e = np.zeros(4)
        mujoco.mju_mulQuat(e, quat[i], conj)
        mujoco.mju_quat2Vel(dq, e, 1.0)
        ang[i] = np.linalg.norm(dq)
    return np.linalg.norm(p - pos, axis=1), ang


def qpjax_run(model, q0, pos, quat, ticks):
    _, c = panda_controller("2L", dt=DT, model=model)
    B = len(q0)
    f32 = jnp.float32
    params = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), c.init_params(f32))
    params["reach"] = params["reach"]._replace(
        position_target=jnp.asarray(pos, f32), orientation_target=jnp.asarray(quat, f32)
    )
    home = jnp.asarray(model.key_qpos[0], f32)
    params["posture"] = params["posture"]._replace(target=jnp.broadcast_to(home, (B, model.nq)))
    solve = jax.vmap(c.solve)
    make = jax.vmap(c.make_data)

    @jax.jit
    def rollout(q):
        def tick(q, _):
            cmd = solve(params, make(q))
            q = q + DT * cmd.joint_velocity
            return q, (cmd.status, cmd.uncertified, cmd.joint_velocity, q)

        return jax.lax.scan(tick, q, None, length=ticks)

    q = jnp.asarray(q0, f32)
    t0 = time.perf_counter()
    jax.block_until_ready(rollout(q))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    q_end, (status, uncertified, v, qs) = jax.block_until_ready(rollout(q))
    run_s = time.perf_counter() - t0
    status, uncertified = np.asarray(status), np.asarray(uncertified)
    v, qs = np.asarray(v, np.float64), np.asarray(qs, np.float64)
    extra = dict(
        ticks_solved=float(np.mean(status == 0)),
        ticks_partial=float(np.mean(status == 1)),
        ticks_none=float(np.mean(status == 2)),
        ticks_uncertified=float(np.mean(uncertified)),
        arms_ever_none=int(np.sum(np.any(status == 2, axis=0))),
        compile_s=compile_s,
        us_per_arm_tick=run_s / (ticks * B) * 1e6,
    )
    return np.asarray(q_end, np.float64), qs, v, extra


def mink_run(model, q0, pos, quat, ticks, posture_cost=POSTURE_WEIGHT):
    import mink

    cfg = mink.Configuration(model)
    frame = mink.FrameTask("tcp", "site", position_cost=1.0, orientation_cost=1.0, gain=GAIN * DT)
    posture = mink.PostureTask(model, cost=posture_cost, gain=GAIN * DT)
    posture.set_target(model.key_qpos[0])
    vmax = np.asarray(model.numeric("velocity_limit").data)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    limits = [mink.ConfigurationLimit(model, gain=1.0), mink.VelocityLimit(model, dict(zip(names, vmax)))]
    B = len(q0)
    v = np.zeros((ticks, B, model.nv))
    failures = 0
    t0 = time.perf_counter()
    for i in range(B):
        frame.set_target(mink.SE3.from_rotation_and_translation(mink.SO3(quat[i]), pos[i]))
        q = q0[i].copy()
        for k in range(ticks):
            cfg.update(q)
            try:
                v[k, i] = mink.solve_ik(cfg, [frame, posture], DT, solver="daqp", damping=1e-6, limits=limits)
            except Exception:  # noqa: BLE001  (an infeasible QP: mink raises; the arm holds still)
                failures += 1
            q = q + DT * v[k, i]
    run_s = time.perf_counter() - t0
    qs = np.asarray(q0)[None] + DT * np.cumsum(v, axis=0)
    return qs[-1], qs, v, dict(solver_failures=failures, us_per_arm_tick=run_s / (ticks * B) * 1e6)


def summarize(system, model, q_end, qs, v, pos, quat, extra):
    pos_err, ang_err = errors(model, q_end, pos, quat)
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    vmax = np.asarray(model.numeric("velocity_limit").data)
    recent = np.abs(v[-STUCK_TICKS:]).max(axis=(0, 2))
    stuck = (recent == 0.0) & (pos_err > 1e-3)
    row = dict(
        system=system,
        arms=len(q_end),
        reached_1mm=int(np.sum(pos_err <= 1e-3)),
        reached_pose=int(np.sum((pos_err <= 1e-3) & (ang_err <= 1e-2))),
        stuck=int(np.sum(stuck)),
        median_position_error_mm=float(np.median(pos_err) * 1e3),
        joint_limit_excess_rad=float(max(0.0, np.max(qs - hi), np.max(lo - qs))),
        velocity_limit_excess=float(max(0.0, np.max(np.abs(v) / vmax - 1.0))),
        **extra,
    )
    print(row, flush=True)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arms", type=int, default=512)
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--systems", default="qpjax,mink,mink-light", help="comma-separated: qpjax, mink, mink-light")
    ap.add_argument("--quick", action="store_true", help="print, write no results file")
    args = ap.parse_args(argv)
    from qpjax import models

    model = models.panda()
    q0, pos, quat = draw(model, args.arms, args.seed)
    env = environment()
    rows = []
    runs = {
        "qpjax": ("qpjax 2L (float32)", qpjax_run),
        "mink": ("mink 1.3 (float64, DAQP), posture cost 0.1", mink_run),
        # one weighted level: the posture pulls the TCP off its target by ~cost × |q − home|;
        # at 1e-4 it stands in for the hierarchy's lower level
        "mink-light": (
            "mink 1.3 (float64, DAQP), posture cost 1e-4",
            lambda *a: mink_run(*a, posture_cost=1e-4),
        ),
    }
    for name in args.systems.split(","):
        label, run = runs[name]
        q_end, qs, v, extra = run(model, q0, pos, quat, args.ticks)
        rows.append(summarize(label, model, q_end, qs, v, pos, quat, extra))
        lines = [
            "# Closed loop: the README's Panda controller beside mink",
            "",
            f"{env['device']}, {env['date']}; `benchmarks/closed_loop.py`, {args.arms} arms × {args.ticks} ticks "
            f"of {DT} s from uniform random states to random reachable poses. `stuck`: command zero on each of the "
            f"last {STUCK_TICKS} ticks while more than 1 mm away. Limit excess: the worst over every arm and tick "
            "(joint position in rad, velocity as a fraction of its limit).",
            "",
        ]
        lines += markdown_table(
            rows,
            [
                ("system", "system", "s"),
                ("arms", "arms", "d"),
                ("within 1 mm", "reached_1mm", "d"),
                ("within 1 mm, 1e-2 rad", "reached_pose", "d"),
                ("stuck", "stuck", "d"),
                ("median error mm", "median_position_error_mm", ".3f"),
                ("joint-limit excess", "joint_limit_excess_rad", ".2e"),
                ("velocity-limit excess", "velocity_limit_excess", ".2e"),
                ("µs per arm-tick", "us_per_arm_tick", ".1f"),
            ],
        )
        lines += status_lines(
            rows,
            [("none, uncertified iterate sent", "ticks_uncertified", ".4f"), ("arms ever none", "arms_ever_none", "d")],
        )
        payload = {"environment": env, "arms": args.arms, "ticks": args.ticks, "dt": DT, "rows": rows}
        if args.quick:
            print("\n".join(lines))
        else:
            save("closed_loop", payload, "\n".join(lines) + "\n", quiet=True)  # after every system
    if not args.quick:
        print("\n".join(lines))


if __name__ == "__main__":
    main()
