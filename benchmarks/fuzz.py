"""Fuzz: random hierarchies and controller states, bad numbers included, against
the float64 reference.

Every input of a hierarchy class is drawn by a seeded generator (one fixed
structure a batch, so each structure compiles once):

* ``plain``: random tasks over 1–4 levels, a box and general rows;
* ``saturated``: a tight box that the top level runs into;
* ``local_infeasible``: a level-local row that contradicts the box (that level
  and the ones below it cannot be solved);
* ``cost_scale``: one level's task scaled by 1e3–1e4 (costs ~1e8 beside O(1) rows);
* ``tiny_scale``: one level's task scaled by 1e-4–1e-3;
* ``zero_weight``: one level, or half its rows, of weight 0;
* ``row_scale``: constraint rows scaled by 1e-3 … 1e3, box bounds up to 1e3;
* ``huge_bounds``: bounds of 1e6–1e12 or ``+inf`` on some rows;
* ``bad_values``: NaN / ±inf in a random entry of ``A``, ``b``, a weight, ``G``
  or ``h``.

Checks, per input, in float32 and float64: every output field of
:class:`qpjax.HierarchySolution` is finite (``residual`` may be ``inf`` where
it is not computable: it is a diagnostic, not a command); every level reported
solved agrees with the textbook float64 reference given the solution qpjax
handed it (``qpjax/testing/textbook.py``; ``qpjax.testing.fuzz.check``): the
reference can solve it, its cost at its own solution and at the command is not
above the reference's optimum by more than ``COST_TOL`` (relative,
``1 + |cost|``) plus what rounding the task residual ``A x − b`` to
``ROUNDING × (|b| + |A||x|)`` per row allows, and no row is violated by more
than ``VIOLATION_TOL`` (relative, ``1 + |h_i| + |G_i||x|``). A false failure is
a first unsolved level that the reference solves given the level above.

Controllers: random states of the Panda 2-level velocity and torque
controllers and of the 8-thruster ROV, with NaN, ±inf and huge entries in
``qpos``, ``qvel`` and targets: every command field finite, and a
non-finite state never ``SOLUTION_FOUND``. The AUV and arm envs under NaN
actions: finite observations, rewards and metrics.

    python -m benchmarks.fuzz --problems 100000     # from the repository root
    python -m benchmarks.fuzz --problems 2000 --quick

Results: ``benchmarks/results/fuzz_<device>.{json,md}``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time
from collections import Counter

import jax

import qpjax  # noqa: F401  (XLA flags before jax starts)

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import environment, markdown_table, save  # noqa: E402
from qpjax.testing.fuzz import CLASSES, COST_TOL, STRUCTURES, VIOLATION_TOL, check, draw, terms  # noqa: E402


def hierarchy_fuzz(problems, dtype, seed, pool, batch=512):
    rows, failures, counts = [], [], Counter()
    per = max(1, problems // len(STRUCTURES))
    for s_idx, structure in enumerate(STRUCTURES):
        rng = np.random.default_rng(seed + 1000 * s_idx)
        solve = jax.jit(jax.vmap(lambda lv, gi, ge: qpjax.solve_hierarchy(lv, gi, ge)))
        done = 0
        while done < per:
            B = min(batch, per - done)
            cls = rng.choice(CLASSES, size=B)
            problems_np = [draw(structure, c, rng) for c in cls]
            built = [terms(a, dtype) for a in problems_np]
            stacked = jax.tree.map(lambda *a: np.stack(a), *built)
            sol = jax.block_until_ready(solve(*stacked))
            x, ls, lx, st = (np.asarray(a) for a in (sol.x, sol.num_levels_solved, sol.level_x, sol.status))
            finite_fields = np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(lx), axis=(1, 2))
            counts["non_finite_output"] += int(np.sum(~finite_fields))
            results = pool.map(check, [(problems_np[i], dtype, x[i], ls[i], lx[i]) for i in range(B)], chunksize=16)
            for i, (f, note) in enumerate(results):
                counts[f"{cls[i]}:{['solved', 'partial', 'none'][int(st[i])]}"] += 1
                counts[f"{cls[i]}:problems"] += 1
                if note:
                    counts[note] += 1
                    counts[f"{cls[i]}:{note}"] += 1
                if f:
                    counts["false_claims"] += 1
                    failures.append(
                        {
                            "structure": s_idx,
                            "class": str(cls[i]),
                            "status": int(st[i]),
                            "num_levels_solved": int(ls[i]),
                            "why": f,
                            "seed": seed + 1000 * s_idx,
                            "index": done + i,
                        }
                    )
            done += B
        print(
            f"  {np.dtype(dtype).name} structure {s_idx}: {done} problems, {counts['false_claims']} false claims "
            f"so far",
            flush=True,
        )
    rows.append(
        {
            "dtype": np.dtype(dtype).name,
            "problems": per * len(STRUCTURES),
            "non_finite": counts["non_finite_output"],
            "false_claims": counts["false_claims"],
            "false_failures": counts["false failure"],
            "false_failure_rate": counts["false failure"] / max(1, per * len(STRUCTURES)),
        }
    )
    return rows, failures, counts


def controller_fuzz(states, seed):
    """Panda velocity and torque controllers, the ROV: random and broken states."""
    from qpjax import constraints, models, tasks

    rng = np.random.default_rng(seed)
    out = []
    panda = models.panda()
    for torque in (False, True):
        ctrl = qpjax.KinematicTreeController(panda, dt=0.01, force_output=torque)
        ctrl.add_task("reach", tasks.BodyPoseTask("tcp"), priority=0)
        ctrl.add_task("posture", tasks.JointPositionTask(), priority=1, weight=0.1)
        ctrl.add_constraint("position", constraints.JointPositionConstraint())
        ctrl.add_constraint("velocity", constraints.JointVelocityConstraint())
        if torque:
            ctrl.add_task("effort", tasks.JointForceTask(), priority=1, weight=1e-4)
        c = ctrl.build()
        out.append(
            (
                f"panda {'torque' if torque else 'velocity'}",
                c,
                ("q", "v", "t") if torque else ("q", "t"),
                ("reach", "position_target"),
            )
        )
    rov = models.load("rov8")
    ctrl = qpjax.AUVController(rov, vehicle="hull", dt=0.02)
    ctrl.add_task("pose", tasks.VehiclePoseTask("hull"), priority=0)
    ctrl.add_task("least", tasks.LeastThrustTask(), priority=1, weight=1e-3)
    ctrl.add_constraint("thrust", constraints.ThrustLimitConstraint())
    out.append(("rov8", ctrl.build(), ("q", "v", "t"), ("pose", "position_target")))
    rows = []
    for name, c, reads, (task, field) in out:
        solve = jax.jit(jax.vmap(c.solve))
        per, bad_fields, false_ok, done = states // len(out), 0, 0, 0
        while done < per:
            B = min(1024, per - done)
            mjm = c.model
            q = np.tile(mjm.qpos0, (B, 1)) + rng.normal(size=(B, mjm.nq)) * 0.5
            v = rng.normal(size=(B, mjm.nv))
            p = jax.tree.map(
                lambda a: np.broadcast_to(np.asarray(a), (B,) + a.shape).copy(), c.init_params(jnp.float32)
            )
            target = getattr(p[task], field)
            target += rng.normal(size=target.shape) * 0.3
            broken = rng.random(B) < 0.5
            for i in np.where(broken)[0]:
                arr = rng.choice(["q", "v", "t"])
                val = rng.choice([np.nan, np.inf, -np.inf, 1e12, -1e12])
                a = {"q": q, "v": v, "t": target}[arr]
                a[i, rng.integers(a.shape[1])] = val
            p[task] = p[task]._replace(**{field: target})
            data = jax.vmap(c.make_data)(jnp.asarray(q, jnp.float32), jnp.asarray(v, jnp.float32))
            cmd = solve(jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), p), data)
            fields = [a for a in cmd if a is not None]
            finite = np.ones(B, bool)
            for a in fields:
                a = np.asarray(a)
                finite &= np.all(np.isfinite(a.reshape(B, -1)), axis=1)
            bad_fields += int(np.sum(~finite))
            given = {"q": q, "v": v, "t": target.reshape(B, -1)}
            nonfinite_in = np.zeros(B, bool)
            for key in reads:  # the inputs this controller reads (a velocity controller reads no qvel)
                nonfinite_in |= ~np.all(np.isfinite(given[key]), axis=1)
            false_ok += int(np.sum(nonfinite_in & (np.asarray(cmd.status) == qpjax.Status.SOLUTION_FOUND)))
            done += B
        rows.append(
            {
                "controller": name,
                "states": per,
                "non_finite_command": bad_fields,
                "solved_with_non_finite_state": false_ok,
            }
        )
        print(" ", rows[-1], flush=True)
    return rows


def env_fuzz(steps, seed):
    from qpjax.envs import ArmReach, AUVStationKeeping

    rows = []
    for env in (AUVStationKeeping(), ArmReach()):
        B = 64
        keys = jax.random.split(jax.random.PRNGKey(seed), B)
        state = jax.jit(jax.vmap(env.reset))(keys)
        step = jax.jit(jax.vmap(env.step))
        rng = np.random.default_rng(seed)
        bad = 0
        for _ in range(steps // B):
            a = rng.normal(size=(B, env.action_size)).astype(np.float32)
            a[rng.random(a.shape) < 0.2] = np.nan
            state = step(state, jnp.asarray(a))
            leaves = [state.obs, state.reward] + list(state.metrics.values())
            ok = np.ones(B, bool)
            for leaf in leaves:
                ok &= np.all(np.isfinite(np.asarray(leaf).reshape(B, -1)), axis=1)
            bad += int(np.sum(~ok))
        rows.append({"env": type(env).__name__, "steps": (steps // B) * B, "non_finite": bad})
        print(" ", rows[-1], flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problems", type=int, default=100_000, help="hierarchies per dtype")
    ap.add_argument("--states", type=int, default=33_000, help="controller states")
    ap.add_argument("--env-steps", type=int, default=6_400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="print, write no results file")
    ap.add_argument("--dtypes", default="float32,float64", help="comma-separated")
    args = ap.parse_args(argv)
    t0 = time.time()
    ctx = mp.get_context("spawn")
    with ctx.Pool(2) as pool:
        hier_rows, failures, counts = [], [], Counter()
        for dtype in [np.dtype(d).type for d in args.dtypes.split(",")]:
            r, f, c = hierarchy_fuzz(args.problems, dtype, args.seed, pool)
            hier_rows += r
            failures += [dict(x, dtype=np.dtype(dtype).name) for x in f]
            counts.update({f"{np.dtype(dtype).name}:{k}": v for k, v in c.items()})
    ctrl_rows = controller_fuzz(args.states, args.seed) if args.states else []
    env_rows = env_fuzz(args.env_steps, args.seed) if args.env_steps else []
    payload = {
        "environment": environment(),
        "hierarchies": hier_rows,
        "controllers": ctrl_rows,
        "envs": env_rows,
        "counts": dict(counts),
        "failures": failures[:200],
        "cost_tol": {"float32": COST_TOL[np.float32], "float64": COST_TOL[np.float64]},
        "violation_tol": {"float32": VIOLATION_TOL[np.float32], "float64": VIOLATION_TOL[np.float64]},
        "seconds": time.time() - t0,
    }
    lines = [
        "# Fuzz",
        "",
        f"{payload['environment']['device']}, {payload['environment']['date']}, "
        f"{time.time() - t0:.0f} s. `benchmarks/fuzz.py`; tolerances: cost (given the level above, relative) "
        f"{COST_TOL[np.float32]:g} f32 / {COST_TOL[np.float64]:g} f64, row violation "
        f"{VIOLATION_TOL[np.float32]:g} / {VIOLATION_TOL[np.float64]:g}.",
        "",
        "## Hierarchies",
        "",
    ]
    lines += markdown_table(
        hier_rows,
        [
            ("dtype", "dtype", "s"),
            ("problems", "problems", "d"),
            ("non-finite outputs", "non_finite", "d"),
            ("false claims", "false_claims", "d"),
            ("false failures", "false_failures", "d"),
            ("false-failure rate", "false_failure_rate", ".4f"),
        ],
    )
    lines += ["", "Status by class (`dtype:class:status`: count)", ""]
    lines += [f"- {k}: {v}" for k, v in sorted(counts.items())]
    lines += ["", "## Controllers (half the states broken: NaN, ±inf or 1e12 in qpos, qvel or a target)", ""]
    lines += markdown_table(
        ctrl_rows,
        [
            ("controller", "controller", "s"),
            ("states", "states", "d"),
            ("non-finite command", "non_finite_command", "d"),
            ("SOLUTION_FOUND on a non-finite state", "solved_with_non_finite_state", "d"),
        ],
    )
    lines += ["", "## Envs (20 % of action entries NaN)", ""]
    lines += markdown_table(
        env_rows, [("env", "env", "s"), ("steps", "steps", "d"), ("non-finite obs/reward/metrics", "non_finite", "d")]
    )
    if failures:
        lines += ["", "## First false claims", ""] + [f"- {f}" for f in failures[:20]]
    table = "\n".join(lines) + "\n"
    if args.quick:
        print(table)
        for f in failures[:60]:
            print(f)
    else:
        save("fuzz", payload, table)


if __name__ == "__main__":
    main()
