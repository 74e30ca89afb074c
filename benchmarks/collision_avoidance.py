"""Collision avoidance in closed loop: the 3-joint arm among obstacles
(``arm3_scene``: a pedestal, a ball, a block) reaching random tip targets,
``q ← q + dt·v``, beside mink on the same scene, states, targets, limits,
damper gain and margins.

* qpjax: :func:`qpjax.scenarios.arm3_scene_controller` (tip position at level
  0, gain 10/s, over posture at level 1; joint position and velocity limits;
  :class:`~qpjax.constraints.CollisionAvoidanceConstraint` over the scene's 7
  geom pairs, ``d_min`` 1 cm, detection 10 cm, gain 0.5), float32, the whole
  batch in one jitted ``lax.scan``; and the same controller without the
  collision constraint.
* mink 1.3 (float64, DAQP, one arm at a time): ``FrameTask`` (position cost 1,
  gain ``K dt = 0.1``) and ``PostureTask`` (cost 1e-4) on one weighted level,
  ``ConfigurationLimit``, ``VelocityLimit`` and ``CollisionAvoidanceLimit``
  over the same geom pairs with the same gain, ``d_min`` and detection
  distance (the model's geoms given ``contype = conaffinity = 1``, which mink's
  pair filter needs).

Targets: tip positions uniform in a box in front of the arm (many behind or
inside an obstacle, some at the pedestal, which fold the forearm onto the
base), and start at a fixed clear pose. Reported, by C MuJoCo
(``mj_geomDistance`` over the pairs, every tick): the least distance over the
run, the ticks (arm × tick) below ``d_min − 1 mm`` and below 0, the targets
reached (tip within 1 cm at the end; and so without ever coming within
``d_min − 1 mm``), among them those known reachable with
clearance (the controller without the constraint ends on them at least
``d_min`` clear), and the time per solve; then the
controller's cost per solve at batch 1024, with and without the constraint;
and exploration: uniformly random actions on ``ArmReach("arm3_scene")``, from
raw torques and through the action layer with the scene's collision
avoidance, the steps that end in contact.

    python -m benchmarks.collision_avoidance              # 128 targets, 300 ticks
    python -m benchmarks.collision_avoidance --arms 16 --ticks 100 --quick

Results: ``benchmarks/results/collision_avoidance_<device>.{json,md}``.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from benchmarks.common import environment, markdown_table, save, status_lines, time_jax
from qpjax.envs.common import violation_metrics
from qpjax.scenarios import arm3_scene_controller

DT = 0.01
GAIN = 10.0  # 1/s, the tip task's
MINIMUM, DETECTION, DAMPER_GAIN = 0.01, 0.1, 0.5  # the constraint's defaults
REACHED = 0.01  # m


def draw(arms: int, seed: int):
    """``(q0 (B, 3), targets (B, 3))``: one clear start pose, tip targets in a box
    in front of the arm."""
    rng = np.random.default_rng(seed)
    targets = np.column_stack(
        [rng.uniform(0.0, 0.45, arms), rng.uniform(-0.35, 0.3, arms), rng.uniform(0.0, 0.55, arms)]
    )
    return np.tile([0.0, -0.3, 0.6], (arms, 1)), targets


def least_distances(model, qs, pairs):
    """``(T, B)`` least ``mj_geomDistance`` over ``pairs`` per tick and arm (C MuJoCo)."""
    d = mujoco.MjData(model)
    out = np.zeros(qs.shape[:2])
    for t in range(qs.shape[0]):
        for b in range(qs.shape[1]):
            d.qpos[:] = qs[t, b]
            mujoco.mj_kinematics(model, d)
            out[t, b] = min(mujoco.mj_geomDistance(model, d, g1, g2, 1.0, None) for g1, g2 in pairs)
    return out


def tip_errors(model, q, targets):
    d = mujoco.MjData(model)
    err = np.zeros(len(q))
    for i in range(len(q)):
        d.qpos[:] = q[i]
        mujoco.mj_kinematics(model, d)
        err[i] = np.linalg.norm(d.site("tip").xpos - targets[i])
    return err


def qpjax_run(q0, targets, ticks, collision=True):
    model, c = arm3_scene_controller(dt=DT, collision=collision)
    B = len(q0)
    f32 = jnp.float32
    params = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), c.init_params(f32))
    params["reach"] = params["reach"]._replace(target=jnp.asarray(targets, f32))
    solve, make = jax.vmap(c.solve), jax.vmap(c.make_data)

    @jax.jit
    def rollout(q):
        def tick(q, _):
            cmd = solve(params, make(q))
            q = q + DT * cmd.joint_velocity
            return q, (cmd.status, q)

        return jax.lax.scan(tick, q, None, length=ticks)

    q = jnp.asarray(q0, f32)
    t0 = time.perf_counter()
    jax.block_until_ready(rollout(q))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    q_end, (status, qs) = jax.block_until_ready(rollout(q))
    run_s = time.perf_counter() - t0
    status = np.asarray(status)
    extra = dict(
        ticks_solved=float(np.mean(status == 0)),
        ticks_partial=float(np.mean(status == 1)),
        ticks_none=float(np.mean(status == 2)),
        compile_s=compile_s,
        us_per_solve=run_s / (ticks * B) * 1e6,
    )
    return np.asarray(q_end, np.float64), np.asarray(qs, np.float64), extra


def mink_run(q0, targets, ticks, pairs):
    import mink

    model, _ = arm3_scene_controller(dt=DT, collision=False)
    model.geom_contype[:] = 1  # mink keeps only pairs that pass MuJoCo's contype/conaffinity test
    model.geom_conaffinity[:] = 1
    cfg = mink.Configuration(model)
    frame = mink.FrameTask("tip", "site", position_cost=1.0, orientation_cost=0.0, gain=GAIN * DT)
    posture = mink.PostureTask(model, cost=1e-4, gain=GAIN * DT)
    posture.set_target(model.qpos0)
    vmax = np.asarray(model.numeric("velocity_limit").data)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    collision = mink.CollisionAvoidanceLimit(
        model,
        [([a], [b]) for a, b in pairs],
        gain=DAMPER_GAIN,
        minimum_distance_from_collisions=MINIMUM,
        collision_detection_distance=DETECTION,
    )
    limits = [mink.ConfigurationLimit(model, gain=1.0), mink.VelocityLimit(model, dict(zip(names, vmax))), collision]
    B = len(q0)
    qs = np.zeros((ticks, B, model.nq))
    failures = 0
    t0 = time.perf_counter()
    for i in range(B):
        frame.set_target(mink.SE3.from_translation(targets[i]))
        q = q0[i].copy()
        for k in range(ticks):
            cfg.update(q)
            try:
                v = mink.solve_ik(cfg, [frame, posture], DT, solver="daqp", damping=1e-6, limits=limits)
            except Exception:  # noqa: BLE001  (an infeasible QP: mink raises; the arm holds still)
                failures += 1
                v = np.zeros(model.nv)
            q = q + DT * v
            qs[k, i] = q
    run_s = time.perf_counter() - t0
    return qs[-1], qs, dict(solver_failures=failures, us_per_solve=run_s / (ticks * B) * 1e6)


def summarize(system, model, pairs, q_end, qs, targets, extra, clear=None):
    """One row; ``clear``: the targets known reachable with clearance (``(B,) bool``)."""
    least = least_distances(model, qs, pairs)
    err = tip_errors(model, q_end, targets)
    row = dict(
        system=system,
        arms=len(q_end),
        reached_of_clear=None if clear is None else int(np.sum((err <= REACHED) & clear)),
        least_distance_mm=float(least.min() * 1e3),
        ticks_below_margin=int(np.sum(least < MINIMUM - 1e-3)),
        ticks_in_contact=int(np.sum(least < 0.0)),
        reached=int(np.sum(err <= REACHED)),
        reached_keeping_margin=int(np.sum((err <= REACHED) & (least.min(axis=0) >= MINIMUM - 1e-3))),
        median_tip_error_mm=float(np.median(err) * 1e3),
        **extra,
    )
    print(row, flush=True)
    per_target = dict(error_mm=err * 1e3, least_mm=least.min(axis=0) * 1e3)
    return row, (err <= REACHED) & (least[-1] >= MINIMUM), per_target


def reached_by_one(per_target: dict, a: str, b: str, free: str) -> list[dict]:
    """The targets one of systems ``a`` and ``b`` reaches and the other does not: each
    system's tip error at the end and least distance on the way, and the tip error
    of ``free`` (the controller without the constraint) there."""
    ra, rb = per_target[a]["error_mm"] <= REACHED * 1e3, per_target[b]["error_mm"] <= REACHED * 1e3
    rows = []
    for i in np.flatnonzero(ra != rb):
        row = dict(target=int(i), reached_by=a if ra[i] else b)
        for key, name in ((a, "a"), (b, "b"), (free, "free")):
            row[f"{name}_error_mm"] = float(per_target[key]["error_mm"][i])
            row[f"{name}_least_mm"] = float(per_target[key]["least_mm"][i])
        rows.append(row)
    return rows


def exploration(envs: int, steps: int, seed: int) -> list[dict]:
    """Uniformly random actions, as a policy explores at first, on ``ArmReach("arm3_scene")``
    from raw torques and through the action layer (``ArmReachTwist``, with the scene's
    collision avoidance): steps that end with a link inside an obstacle or link1
    (``metrics["contact"]``) and with a hard limit broken (the env's other
    violation metrics), over ``envs`` episodes of ``steps`` steps."""
    from qpjax.envs import make_core

    rows = []
    for name in ("ArmReach", "ArmReachTwist"):
        env = make_core(name, robot="arm3_scene")
        keys = jax.random.split(jax.random.PRNGKey(seed), envs)

        @jax.jit
        def run(keys, env=env):
            state = jax.vmap(env.reset)(keys)

            def tick(state, key):
                a = jax.random.uniform(key, (envs, env.action_size), minval=-1.0, maxval=1.0)
                state = jax.vmap(env.step)(state, a)
                m = state.metrics
                return state, (violation_metrics(m), m.get("qp_solved", jnp.ones(envs)))

            return jax.lax.scan(tick, state, jax.random.split(keys[0], steps))[1]

        t0 = time.perf_counter()
        violations, solved = jax.device_get(run(keys))
        contact = violations["contact"]
        row = dict(
            env=name + ("" if name == "ArmReach" else " (collision avoidance in the layer)"),
            episodes=envs,
            steps=steps,
            contact_steps=int(contact.sum()),
            episodes_with_contact=int(np.sum(contact.max(axis=0) > 0)),
            range_steps=int(violations["range_violation"].sum()),
            velocity_steps=int(violations["velocity_violation"].sum()),
            saturation_steps=int(violations["saturation"].sum()),
            qp_solved=float(solved.mean()),
            wall_s=time.perf_counter() - t0,
        )
        print(row, flush=True)
        rows.append(row)
    return rows


def cost_per_solve(batch: int) -> list[dict]:
    """µs per solve at ``batch`` (jit(vmap(solve)), float32), with and without the constraint."""
    rows = []
    rng = np.random.default_rng(1)
    for collision in (False, True):
        _, c = arm3_scene_controller(dt=DT, collision=collision)
        params = jax.tree.map(lambda a: jnp.broadcast_to(a, (batch,) + a.shape), c.init_params(jnp.float32))
        q = jnp.asarray(rng.uniform(-1.0, 1.0, (batch, 3)), jnp.float32)
        data = jax.vmap(c.make_data)(q)
        fn = jax.jit(jax.vmap(c.solve))
        compile_s, run_s = time_jax(fn, params, data)
        row = dict(
            system="qpjax arm3 scene, "
            + ("with collision avoidance (7 pairs)" if collision else "no collision constraint"),
            batch=batch,
            us_per_solve=run_s / batch * 1e6,
            compile_s=compile_s,
        )
        print(row, flush=True)
        rows.append(row)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arms", type=int, default=128)
    ap.add_argument("--ticks", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, default=1024, help="batch of the cost-per-solve timing")
    ap.add_argument("--systems", default="qpjax,qpjax-free,mink", help="comma-separated: qpjax, qpjax-free, mink")
    ap.add_argument("--explore", type=int, default=64, help="episodes of random actions (0: none)")
    ap.add_argument("--quick", action="store_true", help="print, write no results file")
    args = ap.parse_args(argv)
    model, c = arm3_scene_controller(dt=DT)
    pairs = list(dict.fromkeys(c.spec.constraints["collision"].geom_ids))  # the geom pairs (a capsule has end rows)
    q0, targets = draw(args.arms, args.seed)
    env = environment()
    rows, cost, explore, one_only = [], [], [], []
    runs = {
        "qpjax": ("qpjax (float32), collision avoidance", lambda: qpjax_run(q0, targets, args.ticks)),
        "qpjax-free": ("qpjax (float32), no collision constraint", lambda: qpjax_run(q0, targets, args.ticks, False)),
        "mink": ("mink 1.3 (float64, DAQP), CollisionAvoidanceLimit", lambda: mink_run(q0, targets, args.ticks, pairs)),
    }

    def report():
        lines = [
            "# Collision avoidance in closed loop: the 3-joint arm among obstacles, beside mink",
            "",
            f"{env['device']}, {env['date']}; `benchmarks/collision_avoidance.py`, {args.arms} tip targets × "
            f"{args.ticks} ticks of {DT} s on `arm3_scene`, {len(pairs)} geom pairs, d_min {MINIMUM * 1e3:.0f} mm, "
            f"detection {DETECTION * 1e3:.0f} mm, damper gain {DAMPER_GAIN}. Distances by C MuJoCo's "
            f"`mj_geomDistance` at every tick; reached: tip within {REACHED * 1e3:.0f} mm at the end; margin "
            "kept: and never below d_min − 1 mm on the way. "
            "Clear: the targets the controller without the constraint reaches at a final pose at least d_min "
            "clear of every pair (reachable with clearance; the rest lie in, or too near, an obstacle).",
            "",
        ]
        lines += markdown_table(
            rows,
            [
                ("system", "system", "s"),
                ("targets", "arms", "d"),
                ("least distance mm", "least_distance_mm", ".2f"),
                ("ticks below d_min − 1 mm", "ticks_below_margin", "d"),
                ("ticks in contact", "ticks_in_contact", "d"),
                ("reached", "reached", "d"),
                ("reached, margin kept", "reached_keeping_margin", "d"),
                ("reached of the clear", "reached_of_clear", "d"),
                ("median tip error mm", "median_tip_error_mm", ".1f"),
                ("solver failures", "solver_failures", "d"),
                ("µs per solve", "us_per_solve", ".1f"),
            ],
        )
        lines += status_lines(rows)
        if one_only:
            lines += [
                "",
                "Targets one of qpjax (collision avoidance) and mink reaches and the other does not: tip error "
                "at the end and least distance on the way of each, and of qpjax without the constraint:",
                "",
            ]
            lines += markdown_table(
                one_only,
                [
                    ("target", "target", "d"),
                    ("reached by", "reached_by", "s"),
                    ("qpjax error mm", "a_error_mm", ".1f"),
                    ("qpjax least mm", "a_least_mm", ".1f"),
                    ("mink error mm", "b_error_mm", ".1f"),
                    ("mink least mm", "b_least_mm", ".1f"),
                    ("unconstrained error mm", "free_error_mm", ".1f"),
                    ("unconstrained least mm", "free_least_mm", ".1f"),
                ],
            )
        if cost:
            lines += ["", f"Cost per solve, batch {args.batch} (`jit(vmap(solve))`, float32):", ""]
            lines += markdown_table(
                cost,
                [
                    ("controller", "system", "s"),
                    ("µs per solve", "us_per_solve", ".2f"),
                    ("compile s", "compile_s", ".1f"),
                ],
            )
        if explore:
            lines += [
                "",
                'Exploration: uniformly random actions on `ArmReach(robot="arm3_scene")` (the physics lets the '
                "arm pass through the obstacles), steps that end with a link inside one or in link1, with a "
                "joint more than 1 mrad past its range or 1 % past its velocity limit, with a torque clipped "
                "(`qpjax.envs.common.VIOLATIONS`):",
                "",
            ]
            lines += markdown_table(
                explore,
                [
                    ("env", "env", "s"),
                    ("episodes", "episodes", "d"),
                    ("steps each", "steps", "d"),
                    ("steps in contact", "contact_steps", "d"),
                    ("episodes with contact", "episodes_with_contact", "d"),
                    ("steps past a joint range", "range_steps", "d"),
                    ("steps past a velocity limit", "velocity_steps", "d"),
                    ("steps with a clipped torque", "saturation_steps", "d"),
                    ("QP solved", "qp_solved", ".4f"),
                ],
            )
        payload = {
            "environment": env,
            "arms": args.arms,
            "ticks": args.ticks,
            "dt": DT,
            "pairs": list(dict.fromkeys(c.spec.constraints["collision"].geom_pairs)),
            "rows": rows,
            "cost_per_solve": cost,
            "exploration": explore,
            "reached_by_one": one_only,
        }
        if args.quick:
            print("\n".join(lines))
        else:
            save("collision_avoidance", payload, "\n".join(lines) + "\n", quiet=True)  # after every measurement
        return lines

    # reachable with clearance, known: the unconstrained controller ends on the target
    # at a pose at least d_min clear of every pair (what the constrained ones can reach)
    clear, per_target = None, {}
    for name in ["qpjax-free"] + [s for s in args.systems.split(",") if s != "qpjax-free"]:
        label, run = runs[name]
        q_end, qs, extra = run()
        row, ends_clear, per_target[name] = summarize(label, model, pairs, q_end, qs, targets, extra, clear)
        if name == "qpjax-free":
            clear = ends_clear
            row["reached_of_clear"] = int(np.sum(clear))
        rows.append(row)
        if {"qpjax", "mink"} <= per_target.keys():
            one_only[:] = reached_by_one(per_target, "qpjax", "mink", "qpjax-free")
        report()
    cost += cost_per_solve(args.batch)
    report()
    if args.explore:
        explore += exploration(args.explore, 200, args.seed)
    print("\n".join(report()))


if __name__ == "__main__":
    main()
