"""How should a level keep what the levels above achieved? A measured answer.

Methods, on the same random hierarchies (qpjax/testing/random_hierarchy.py: 2-4 levels,
rank-deficient and redundant tasks, active bounds, equality constraints):

* ``nullspace``: ``x = x*_{k-1} + P z``, ``P`` the projector onto the null space
  of every row above (qpjax's ``SolverOptions(method="nullspace")``);
* ``band``: ``|A_j x − A_j x*| ≤ δ`` as inequalities (``method="band"``);
* ``equality``: the textbook way, ``A_j x = A_j x*`` as equality constraints
  handed to qpax (redundant rows make its KKT matrix singular); built here
  only for the comparison.

Measured: strictness (largest change of a higher level's achieved task value
caused by the levels below, relative), per-level cost error against the
float64 Clarabel reference, non-finite or failed solves in float32 and
float64, CPU time per problem at batch 1 and 1024, gradient error against
central finite differences (float64).

    python -m benchmarks.freezing_methods [--seeds 16]
"""

import argparse

import jax  # noqa: E402

from benchmarks.common import environment, save, time_jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import qpjax  # noqa: E402
from qpjax.solver.qp import solve_qp  # noqa: E402
from qpjax.testing.random_hierarchy import STRUCTURES, random_hierarchy  # noqa: E402
from qpjax.testing.textbook import textbook_hierarchy  # noqa: E402


def equality_freezing(levels, ineq, eq, iterations=25):
    """Naive: every higher task frozen by equality rows passed to qpax."""
    n = ineq[0].G.shape[1]
    dtype = ineq[0].G.dtype
    G = jnp.concatenate([t.G for t in ineq])
    h = jnp.concatenate([t.h for t in ineq])
    frozen_A, frozen_b, xs = [], [], []
    for lv in levels:
        H = sum(2.0 * (t.A.T * jnp.broadcast_to(t.weight, t.b.shape)) @ t.A for t in lv)
        g = sum(-2.0 * t.A.T @ (jnp.broadcast_to(t.weight, t.b.shape) * t.b) for t in lv)
        H = H + jnp.diag(jnp.where(jnp.diag(H) < 1e-6, 1e-6, 0.0))
        C = jnp.concatenate([e.C for e in eq] + frozen_A) if (eq or frozen_A) else jnp.zeros((0, n), dtype)
        d = jnp.concatenate([e.d for e in eq] + frozen_b) if (eq or frozen_A) else jnp.zeros((0,), dtype)
        x = solve_qp(H, g, G, h, C, d, iterations=iterations, tolerance=None, kappa=1e-8).x
        xs.append(x)
        frozen_A += [t.A for t in lv]
        frozen_b += [t.A @ x for t in lv]
    return xs[-1], jnp.stack(xs)


def make_solver(method):
    if method == "equality":
        return jax.jit(jax.vmap(equality_freezing))
    opts = qpjax.SolverOptions(method=method, iterations=25)

    def run(levels, ineq, eq):
        sol = qpjax.solve_hierarchy(levels, ineq, eq, options=opts)
        return sol.x, sol.level_x, sol.status

    return jax.jit(jax.vmap(run))


def batch(problems):
    return jax.tree.map(lambda *a: np.stack(a), *problems)


def accuracy(method, dtype, seeds):
    f = make_solver(method)
    strict, cost_err, bad, total = [], [], 0, 0
    for s_idx in range(len(STRUCTURES)):
        problems = [random_hierarchy(s_idx, 1000 * s_idx + k, dtype, row_weights=True) for k in range(seeds)]
        out = f(*batch(problems))
        x_all, lx_all = np.asarray(out[0], np.float64), np.asarray(out[1], np.float64)
        failed = ~np.all(np.isfinite(x_all), axis=1)
        if method != "equality":
            failed |= np.asarray(out[2]) != qpjax.Status.SOLUTION_FOUND
        for k, (levels, ineq, eq) in enumerate(problems):
            total += 1
            if failed[k]:
                bad += 1
                continue
            l64 = jax.tree.map(lambda a: np.asarray(a, np.float64), (levels, ineq, eq))
            xs_ref = [o.x for o in textbook_hierarchy(*l64)]
            c = np.asarray(qpjax.level_costs(l64[0], x_all[k]))
            c_ref = np.asarray(qpjax.level_costs(l64[0], xs_ref[-1]))
            cost_err.append(np.max(np.abs(c - c_ref) / (1 + np.abs(c_ref))))
            worst = 0.0
            for j, lv in enumerate(l64[0][:-1]):
                for t in lv:
                    a_k = t.A @ lx_all[k, j]
                    worst = max(worst, np.max(np.abs(t.A @ x_all[k] - a_k)) / (1 + np.max(np.abs(a_k))))
            strict.append(worst)
    med = lambda v: float(np.median(v)) if v else float("nan")
    mx = lambda v: float(np.max(v)) if v else float("nan")
    return dict(
        problems=total,
        failed=bad,
        strictness_median=med(strict),
        strictness_max=mx(strict),
        cost_error_median=med(cost_err),
        cost_error_max=mx(cost_err),
    )


def speed(method, dtype):
    f = make_solver(method)
    out = {}
    for B in (1, 1024):
        problems = [random_hierarchy(0, k, dtype, row_weights=True) for k in range(B)]
        compile_s, run_s = time_jax(f, *batch(problems), repeats=5)
        out[f"us_per_problem_b{B}"] = run_s / B * 1e6
        out[f"compile_s_b{B}"] = compile_s
    return out


def gradient_error(method, seeds):
    """Relative error of d(rᵀx)/d(all targets and Jacobians) along a random direction."""
    errs = []
    for k in range(seeds):
        levels, ineq, eq = random_hierarchy(1, 500 + k, np.float64, row_weights=True)
        r = np.random.default_rng(k).normal(size=ineq[0].G.shape[1])
        if method == "equality":
            fun = jax.jit(lambda lv: jnp.dot(equality_freezing(lv, ineq, eq, iterations=30)[0], r))
        else:
            opts = qpjax.SolverOptions(method=method, iterations=30)
            fun = jax.jit(lambda lv: jnp.dot(qpjax.solve_hierarchy(lv, ineq, eq, options=opts).x, r))
        g = jax.grad(fun)(levels)
        direction = jax.tree.map(lambda a: np.random.default_rng(k + 1).normal(size=np.shape(a)), levels)
        eps = 1e-5
        plus = jax.tree.map(lambda a, d: a + eps * d, levels, direction)
        minus = jax.tree.map(lambda a, d: a - eps * d, levels, direction)
        fd = (float(fun(plus)) - float(fun(minus))) / (2 * eps)
        an = sum(float(np.sum(np.asarray(a) * d)) for a, d in zip(jax.tree.leaves(g), jax.tree.leaves(direction)))
        errs.append(abs(an - fd) / max(abs(fd), 1e-6) if np.isfinite(an) else np.inf)
    return dict(gradient_error_median=float(np.median(errs)), gradient_error_max=float(np.max(errs)))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=16)
    args = ap.parse_args(argv)
    rows = {}
    for method in ("nullspace", "band", "equality"):
        r = {}
        for dtype in (np.float64, np.float32):
            tag = "f64" if dtype == np.float64 else "f32"
            for k, v in accuracy(method, dtype, args.seeds).items():
                r[f"{tag}_{k}"] = v
            for k, v in speed(method, dtype).items():
                r[f"{tag}_{k}"] = v
        r.update(gradient_error(method, max(4, args.seeds // 4)))
        rows[method] = r
        print(method, r, flush=True)
    env = environment()
    lines = [
        f"# Freezing methods ({env['device']}, {env['cpu_count']} cores, {env['date']})",
        "",
        f"{args.seeds} random hierarchies per structure x {len(STRUCTURES)} structures; "
        "reference: float64 Clarabel with explicit equality freezing.",
        "",
        "| metric | " + " | ".join(rows) + " |",
        "|---|" + "---|" * len(rows),
    ]
    for key in rows["nullspace"]:
        vals = []
        for m in rows:
            v = rows[m][key]
            vals.append(f"{v:.3g}" if isinstance(v, float) else str(v))
        lines.append(f"| {key} | " + " | ".join(vals) + " |")
    save("freezing_methods", {"environment": env, "results": rows}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
