"""Throughput of solve_hierarchy on an arm-shaped 2-level problem, beside the
CPU loop a user of the C++ seed would write today.

Problem (n = 7): level 0, a 6-row task ``J x = v*``; level 1, a 7-row posture
``x = x*``; 28 inequality rows (velocity bounds and position-derived bounds on
every joint), all with random values per problem.

* qpjax: ``jit(vmap(solve_hierarchy))``, float32 and float64, batch 1 … 16384,
  fixed iteration count; compile and run time apart.
* peer: DAQP (C, active set) level by level in a Python loop, freezing level 0
  with explicit equality rows, float64 — per problem, over the same data.

    python -m benchmarks.hierarchy_throughput [--batches 1 64 1024 16384]
"""

import argparse

import jax  # noqa: E402

from benchmarks.common import environment, save, time_jax, time_python  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import qpjax  # noqa: E402

N = 7


def arm_problems(batch, dtype, seed=0):
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(batch, 6, N))
    v = rng.normal(size=(batch, 6)) * 0.5
    q_target = rng.normal(size=(batch, N)) * 0.3
    vmax = rng.uniform(0.5, 2.0, size=(batch, N))
    up = rng.uniform(0.1, 2.0, size=(batch, N))
    lo = rng.uniform(0.1, 2.0, size=(batch, N))
    eye = np.broadcast_to(np.eye(N), (batch, N, N))
    G = np.concatenate([eye, -eye, eye, -eye], axis=1)
    h = np.concatenate([vmax, vmax, up, lo], axis=1)
    c = lambda a: jnp.asarray(a, dtype)
    w = np.ones(batch)
    levels = [[qpjax.LeastSquares(c(J), c(v), c(w))], [qpjax.LeastSquares(c(eye), c(q_target), c(w))]]
    return levels, [qpjax.Inequality(c(G), c(h))]


def make_qpjax(options):
    return jax.jit(jax.vmap(lambda lv, iq: qpjax.solve_hierarchy(lv, iq, options=options)))


def daqp_loop(levels, ineq, count):
    """Level by level with DAQP, as the seed does it (level 1 frozen by equalities)."""
    import daqp

    arr = lambda a: np.array(a, np.float64)  # writable copies: daqp takes no read-only buffers
    J, v = arr(levels[0][0].A), arr(levels[0][0].b)
    qt = arr(levels[1][0].b)
    G, h = arr(ineq[0].G), arr(ineq[0].h)
    eps = 1e-6
    out = np.zeros((count, N))
    ok = np.zeros(count, bool)

    def run():
        for i in range(count):
            H0 = 2 * J[i].T @ J[i]
            H0 = H0 + np.diag(np.where(np.diag(H0) < eps, eps, 0.0))
            f0 = -2 * J[i].T @ v[i]
            x0, _, e0, _ = daqp.solve(H0, f0, G[i], h[i], np.full(28, -1e30), np.zeros(28, np.int32))
            H1 = 2 * np.eye(N)
            f1 = -2 * qt[i]
            A1 = np.vstack([G[i], J[i]])
            Jx = J[i] @ x0
            bu = np.concatenate([h[i], Jx])
            bl = np.concatenate([np.full(28, -1e30), Jx])
            sense = np.concatenate([np.zeros(28, np.int32), np.full(6, 5, np.int32)])
            x1, _, e1, _ = daqp.solve(H1, f1, A1, bu, bl, sense)
            out[i] = x1
            ok[i] = (e0 == 1) and (e1 == 1)

    return run, out, ok


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 16384])
    ap.add_argument("--iterations", type=int, default=15)
    ap.add_argument("--skip-peer", action="store_true")
    args = ap.parse_args(argv)
    env = environment()
    results = {"qpjax": [], "peer": None}
    for dtype, name in ((jnp.float32, "float32"), (jnp.float64, "float64")):
        f = make_qpjax(qpjax.SolverOptions(iterations=args.iterations))
        for B in args.batches:
            levels, ineq = arm_problems(B, dtype)
            compile_s, run_s = time_jax(f, levels, ineq, repeats=5)
            sol = f(levels, ineq)
            solved = float(np.mean(np.asarray(sol.status) == 0))
            row = dict(
                dtype=name,
                batch=B,
                compile_s=compile_s,
                run_s=run_s,
                solves_per_s=B / run_s,
                us_per_solve=run_s / B * 1e6,
                solved_fraction=solved,
            )
            results["qpjax"].append(row)
            print(row, flush=True)
    if not args.skip_peer:
        count = 500
        levels, ineq = arm_problems(count, jnp.float64)
        run, out, ok = daqp_loop(levels, ineq, count)
        t = time_python(run, repeats=5)
        ref = make_qpjax(qpjax.SolverOptions(iterations=30))(levels, ineq)
        agree = float(np.max(np.abs(np.asarray(ref.x) - out)[ok]))
        results["peer"] = dict(
            solver="daqp level by level, Python loop, float64",
            problems=count,
            us_per_solve=t / count * 1e6,
            solves_per_s=count / t,
            solved_fraction=float(ok.mean()),
            max_abs_diff_vs_qpjax_f64=agree,
        )
        print(results["peer"], flush=True)
    lines = [
        f"# solve_hierarchy throughput, 2-level arm-shaped problem ({env['device']}, "
        f"{env['cpu_count']} CPU cores, jax {env['versions'].get('jax')}, qpax {env['versions'].get('qpax')}, "
        f"{env['date']})",
        "",
        f"n = 7, 6-row task over 7-row posture, 28 inequality rows, {args.iterations} fixed iterations a level.",
        "",
        "| solver | dtype | batch | solves/s | µs/solve | compile s | solved |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results["qpjax"]:
        lines.append(
            f"| qpjax | {r['dtype']} | {r['batch']} | {r['solves_per_s']:.3g} | {r['us_per_solve']:.3g} | "
            f"{r['compile_s']:.2f} | {r['solved_fraction']:.3f} |"
        )
    if results["peer"]:
        p = results["peer"]
        lines.append(
            f"| DAQP loop (CPU, this machine) | float64 | 1 at a time | {p['solves_per_s']:.3g} | "
            f"{p['us_per_solve']:.3g} | – | {p['solved_fraction']:.3f} |"
        )
    save("hierarchy_throughput", {"environment": env, "results": results}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
