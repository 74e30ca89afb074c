"""solve_hierarchy against the textbook float64 reference (qpjax/testing/textbook.py:
each level's optimum given what the levels above achieved, no inequality frozen)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import qpjax
from qpjax.testing.random_hierarchy import STRUCTURES, random_hierarchy
from qpjax.testing.textbook import level_optimum, lexicographic, textbook_hierarchy

OPTIONS = {
    "nullspace": qpjax.SolverOptions(method="nullspace", iterations=25),
    "band": qpjax.SolverOptions(method="band", iterations=25),
}
_solvers = {}


def solver(method):
    """One jitted solve per method for the whole module (jax caches per structure)."""
    if method not in _solvers:
        opts = OPTIONS[method]
        _solvers[method] = jax.jit(
            lambda lv, iq, eq=(), fb=None: qpjax.solve_hierarchy(lv, iq, eq, options=opts, fallback=fb)
        )
    return _solvers[method]


# (dtype, method) -> (relative cost tolerance, strictness tolerance, feasibility tolerance)
TOL = {
    (np.float64, "nullspace"): (1e-5, 1e-6, 1e-7),
    (np.float32, "nullspace"): (3e-2, 2e-3, 1e-3),
    (np.float64, "band"): (1e-4, 3e-6, 1e-7),
}


def _f64(tree):
    return jax.tree.map(lambda a: np.asarray(a, np.float64), tree)


@pytest.mark.parametrize("dtype,method", list(TOL))
@pytest.mark.slow
@settings(max_examples=12, deadline=None, derandomize=True)  # the same examples on every CI run
@given(structure=st.integers(0, len(STRUCTURES) - 1), seed=st.integers(0, 10**6))
def test_random_hierarchy_matches_reference(dtype, method, structure, seed):
    levels, ineq, eq = random_hierarchy(structure, seed, dtype)
    sol = solver(method)(levels, ineq, eq)
    levels64, ineq64, eq64 = _f64((levels, ineq, eq))
    ref = textbook_hierarchy(levels64, ineq64, eq64)
    assert all(o.feasible for o in ref)
    xs_ref = [o.x for o in ref]
    cost_tol, strict_tol, feas_tol = TOL[(dtype, method)]
    assert int(sol.status) == qpjax.Status.SOLUTION_FOUND, sol.residual
    x = np.asarray(sol.x, np.float64)
    cost = np.asarray(qpjax.level_costs(levels64, x))
    cost_ref = np.asarray(qpjax.level_costs(levels64, xs_ref[-1]))
    if method == "band":
        # the band lets level k move A_j x by δ: a level below may gain up to its
        # multipliers × δ on the exact hierarchy, never lose (strictness below)
        assert lexicographic(cost, cost_ref, cost_tol) <= 0, (cost, cost_ref)
    else:
        np.testing.assert_allclose(cost, cost_ref, rtol=cost_tol, atol=cost_tol)
    # hard constraints hold
    for t in ineq64:
        assert np.max(t.G @ x - t.h) <= feas_tol * (1 + np.max(np.abs(t.h)))
    for t in eq64:
        assert np.max(np.abs(t.C @ x - t.d)) <= 10 * feas_tol * (1 + np.max(np.abs(t.d)))
    # strictness: what level k achieved, no lower level changes
    level_x = np.asarray(sol.level_x, np.float64)
    for k, lv in enumerate(levels64[:-1]):
        for t in lv:
            scale = 1 + np.max(np.abs(t.A @ level_x[k]))
            assert np.max(np.abs(t.A @ x - t.A @ level_x[k])) <= strict_tol * scale


@pytest.mark.slow
def test_float32_nullspace_never_nan():
    """The float32 robustness that the freezing-method comparison measures, in short."""
    f = solver("nullspace")
    for structure in range(len(STRUCTURES)):
        for seed in range(5):
            sol = f(*random_hierarchy(structure, seed, np.float32))
            assert np.all(np.isfinite(np.asarray(sol.x)))
            assert int(sol.status) == qpjax.Status.SOLUTION_FOUND


# --- status ---------------------------------------------------------------------------


def _box(n, lo, hi, dtype=np.float64):
    return qpjax.Inequality(
        np.vstack([np.eye(n), -np.eye(n)]).astype(dtype),
        np.concatenate([np.full(n, hi), -np.full(n, lo)]).astype(dtype),
    )


@pytest.mark.parametrize("method", ["nullspace", "band"])
@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10**6), gap=st.floats(0.1, 5.0))
def test_infeasible_global_constraints_give_no_solution(method, seed, gap):
    rng = np.random.default_rng(seed)
    n = 4
    levels = [
        [qpjax.LeastSquares(rng.normal(size=(3, n)), rng.normal(size=3))],
        [qpjax.LeastSquares(np.eye(n), np.zeros(n))],
    ]
    ineq = [_box(n, gap, -gap)]  # lower bound above upper bound
    fallback = rng.normal(size=n)
    sol = solver(method)(levels, ineq, (), fallback)
    assert int(sol.status) == qpjax.Status.NO_SOLUTION
    assert int(sol.num_levels_solved) == 0
    np.testing.assert_allclose(sol.x, fallback)


@pytest.mark.parametrize("method", ["nullspace", "band"])
@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_level_local_constraint_makes_level_2_infeasible(method, seed):
    rng = np.random.default_rng(seed)
    n = 4
    J0, J1 = rng.normal(size=(1, n)), rng.normal(size=(2, n))
    t0 = qpjax.LeastSquares(J0, rng.normal(size=1))
    t1 = qpjax.LeastSquares(J1, rng.normal(size=2))
    t2 = qpjax.LeastSquares(np.eye(n), rng.normal(size=n))
    # level 2 alone: x_0 >= 1 and x_0 <= -1
    bad = qpjax.Inequality(np.array([[1.0, 0, 0, 0], [-1.0, 0, 0, 0]]), np.array([-1.0, -1.0]))
    box = _box(n, -3.0, 3.0)
    sol = solver(method)([[t0], [t1], [t2, bad]], [box])
    ref = textbook_hierarchy([[t0], [t1], [t2, bad]], [box])
    assert [o.feasible for o in ref] == [True, True, False]
    ref_xs = [o.x for o in ref]
    assert int(sol.status) == qpjax.Status.PARTIAL_SOLUTION_FOUND
    assert int(sol.num_levels_solved) == 2
    np.testing.assert_allclose(sol.x, sol.level_x[1])
    # the level-1 solution is the reference's level-1 optimum (same frozen values)
    for t in (t0, t1):
        np.testing.assert_allclose(t.A @ np.asarray(sol.x), t.A @ ref_xs[1], atol=1e-5)


# one compile per dtype for the three NaN positions (same shapes)
_sum_x_grad = jax.jit(jax.grad(lambda lv, iq: jnp.sum(qpjax.solve_hierarchy(lv, iq, options=OPTIONS["nullspace"]).x)))


@pytest.mark.parametrize("dtype", [pytest.param(np.float64, marks=pytest.mark.slow), np.float32])  # RL runs in float32
@pytest.mark.parametrize("where", ["level0", "level1", "constraint"])
def test_nan_target_never_gives_nan(dtype, where):
    rng = np.random.default_rng(1)
    n = 5
    b0, b1, h = rng.normal(size=3), rng.normal(size=n), np.ones(2 * n)
    {"level0": b0, "level1": b1, "constraint": h}[where][0] = np.nan
    levels = [
        [qpjax.LeastSquares(rng.normal(size=(3, n)).astype(dtype), b0.astype(dtype))],
        [qpjax.LeastSquares(np.eye(n, dtype=dtype), b1.astype(dtype))],
    ]
    ineq = [qpjax.Inequality(np.vstack([np.eye(n), -np.eye(n)]).astype(dtype), h.astype(dtype))]
    sol = solver("nullspace")(levels, ineq, [])
    assert np.all(np.isfinite(np.asarray(sol.x)))
    assert int(sol.status) != qpjax.Status.SOLUTION_FOUND
    expected = {"level0": 0, "level1": 1, "constraint": 0}[where]
    assert int(sol.num_levels_solved) == expected
    # gradients stay finite too
    g = _sum_x_grad(levels, ineq)
    assert all(np.all(np.isfinite(np.asarray(a))) for a in jax.tree.leaves(g))


# --- weights and levels --------------------------------------------------------------


def test_weights_trade_off_within_a_level_and_not_across():
    rng = np.random.default_rng(3)
    n = 3
    A1, b1 = rng.normal(size=(3, n)), rng.normal(size=3)
    A2, b2 = rng.normal(size=(3, n)), rng.normal(size=3)
    w1, w2 = 5.0, 0.2
    f = jax.jit(lambda lv: qpjax.solve_hierarchy(lv, options=qpjax.SolverOptions(regularization=1e-12)))
    same = f([[qpjax.LeastSquares(A1, b1, w1), qpjax.LeastSquares(A2, b2, w2)]])
    expected = np.linalg.lstsq(
        np.vstack([np.sqrt(w1) * A1, np.sqrt(w2) * A2]),
        np.concatenate([np.sqrt(w1) * b1, np.sqrt(w2) * b2]),
        rcond=None,
    )[0]
    np.testing.assert_allclose(same.x, expected, atol=1e-8)
    # two levels: lexicographic, whatever the weights
    lex_ref = [o.x for o in textbook_hierarchy([[qpjax.LeastSquares(A1, b1)], [qpjax.LeastSquares(A2, b2)]])]
    for wa, wb in [(1.0, 1.0), (1e-3, 1e3), (1e3, 1e-3)]:
        two = f([[qpjax.LeastSquares(A1, b1, wa)], [qpjax.LeastSquares(A2, b2, wb)]])
        np.testing.assert_allclose(two.x, lex_ref[-1], atol=1e-6)
        # A1 (3x3, full rank) fixes x entirely: level 1 cannot move it
        np.testing.assert_allclose(two.x, np.linalg.solve(A1, b1), atol=1e-6)


def test_priority_gaps_are_four_ordered_levels():
    rng = np.random.default_rng(4)
    n = 4
    tasks = {p: qpjax.LeastSquares(rng.normal(size=(1, n)), rng.normal(size=1)) for p in (50, 0, 10, 1)}
    tasks[99] = qpjax.LeastSquares(np.eye(n), np.zeros(n))
    levels = qpjax.levels_by_priority([(p, t) for p, t in tasks.items()])
    assert len(levels) == 5
    assert [lv[0] for lv in levels] == [tasks[p] for p in (0, 1, 10, 50, 99)]
    sol = jax.jit(qpjax.solve_hierarchy)(levels)
    ref = [o.x for o in textbook_hierarchy([[tasks[p]] for p in (0, 1, 10, 50, 99)])]
    assert int(sol.num_levels_solved) == 5
    np.testing.assert_allclose(sol.x, ref[-1], atol=1e-6)


def test_linear_term_above_lowest_level_is_rejected():
    n = 2
    with pytest.raises(ValueError, match="lowest level"):
        qpjax.solve_hierarchy([[qpjax.Linear(np.ones(n))], [qpjax.LeastSquares(np.eye(n), np.zeros(n))]])
    # on the lowest level it is allowed and matches the reference
    levels = [[qpjax.LeastSquares(np.ones((1, n)), np.ones(1))], [qpjax.Linear(np.array([1.0, -1.0]))]]
    ineq = [_box(n, -1.0, 2.0)]
    sol = jax.jit(lambda lv, iq: qpjax.solve_hierarchy(lv, iq, options=OPTIONS["nullspace"]))(levels, ineq)
    ref = [o.x for o in textbook_hierarchy(levels, ineq)]
    np.testing.assert_allclose(sol.x, ref[-1], atol=1e-5)


def test_bad_input_errors():
    n = 3
    with pytest.raises(ValueError, match="negative weight"):
        qpjax.solve_hierarchy([qpjax.LeastSquares(np.eye(n), np.zeros(n), -1.0)])
    with pytest.raises(ValueError, match="b has shape"):
        qpjax.solve_hierarchy([qpjax.LeastSquares(np.eye(n), np.zeros(n + 1))])
    with pytest.raises(ValueError, match="disagree on the number of variables"):
        qpjax.solve_hierarchy(
            [qpjax.LeastSquares(np.eye(n), np.zeros(n))], [qpjax.Inequality(np.eye(n + 1), np.ones(n + 1))]
        )
    with pytest.raises(TypeError, match="expected LeastSquares"):
        qpjax.solve_hierarchy([[np.eye(n)]])
    with pytest.raises(ValueError, match="iterations"):
        qpjax.SolverOptions(iterations=0)


def test_negative_traced_weight_is_not_solved():
    n = 3
    f = jax.jit(lambda w: qpjax.solve_hierarchy([qpjax.LeastSquares(np.eye(n), np.ones(n), w)]))
    assert int(f(1.0).status) == qpjax.Status.SOLUTION_FOUND
    bad = f(-1.0)
    assert int(bad.status) == qpjax.Status.NO_SOLUTION and np.all(np.isfinite(bad.x))


# --- batching, compilation, gradients ------------------------------------------------


@pytest.mark.slow
def test_vmap_equals_loop_and_no_recompile():
    traces = []

    def solve(lv, iq, eq):
        traces.append(1)
        return qpjax.solve_hierarchy(lv, iq, eq, options=OPTIONS["nullspace"])

    f = jax.jit(jax.vmap(solve))
    problems = [random_hierarchy(1, s, row_weights=True) for s in range(6)]
    batch = jax.tree.map(lambda *a: np.stack(a), *problems)
    sol = f(*batch)
    single = jax.jit(solve)
    for i, p in enumerate(problems):
        s = single(*p)
        np.testing.assert_allclose(sol.x[i], s.x, atol=1e-9)
        assert int(sol.status[i]) == int(s.status)
    n_traces = len(traces)
    batch2 = jax.tree.map(lambda a: a * 1.1, batch)
    f(*batch2)
    single(*problems[1])
    assert len(traces) == n_traces  # new values: no new trace


def _fd_check(fun, args, eps=1e-4, rtol=0.05):
    """Central finite differences of a scalar fun against jax.grad, for every leaf."""
    grads = jax.jit(jax.grad(fun))(args)
    leaves, tree = jax.tree.flatten(args)
    gleaves = jax.tree.leaves(grads)
    rng = np.random.default_rng(0)
    for li, (leaf, g) in enumerate(zip(leaves, gleaves)):
        leaf = np.asarray(leaf, np.float64)
        g = np.asarray(g)
        assert np.all(np.isfinite(g))
        direction = rng.normal(size=leaf.shape)

        def at(t):
            new = list(leaves)
            new[li] = leaf + t * direction
            return float(fun(jax.tree.unflatten(tree, new)))

        fd = (at(eps) - at(-eps)) / (2 * eps)
        an = float(np.sum(g * direction))
        assert abs(fd - an) <= rtol * max(abs(fd), 1e-3), (li, fd, an)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["nullspace", "band"])
def test_gradients_match_finite_differences(method):
    rng = np.random.default_rng(7)
    n = 5
    r = rng.normal(size=n)
    args = dict(
        A0=rng.normal(size=(2, n)),
        b0=rng.normal(size=2),
        w0=np.array(1.5),
        A1=rng.normal(size=(3, n)),
        b1=rng.normal(size=3),
        w1=rng.uniform(0.5, 2, 3),
        A2=np.eye(n) + 0.1 * rng.normal(size=(n, n)),
        b2=rng.normal(size=n),
        G=np.vstack([np.eye(n), -np.eye(n)]),
        h=np.full(2 * n, 0.6),
        C=rng.normal(size=(1, n)),
        d=np.array([0.1]),
    )
    # one bound clearly active, the others clearly inactive (smooth case)
    args["h"][0] = 0.05
    args["b2"][0] = 3.0
    opts = qpjax.SolverOptions(method=method, iterations=30)

    def fun(a):
        levels = [
            [qpjax.LeastSquares(a["A0"], a["b0"], a["w0"])],
            [qpjax.LeastSquares(a["A1"], a["b1"], a["w1"])],
            [qpjax.LeastSquares(a["A2"], a["b2"])],
        ]
        sol = qpjax.solve_hierarchy(
            levels, [qpjax.Inequality(a["G"], a["h"])], [qpjax.Equality(a["C"], a["d"])], options=opts
        )
        return jnp.dot(sol.x, r)

    fun = jax.jit(fun)
    assert np.isfinite(fun(args))
    _fd_check(fun, args, rtol=0.05 if method == "nullspace" else 0.1)


@pytest.mark.slow
def test_tolerance_mode_reports_convergence():
    """Tolerance mode stops on qpax's test and reports convergence per level; with
    too few fixed iterations some levels are reported not converged, and every
    level reported solved has the reference's cost (the active-set refinement
    can finish what one interior-point step started)."""
    levels, ineq, eq = random_hierarchy(0, 11)
    ref = [o.x for o in textbook_hierarchy(levels, ineq, eq)]
    # 1e-8: a lower level's cost amplifies the residual error left in a higher level
    # through the active bounds (here, at 1e-6, a 2e-6 excess at level 0 moved level 1's cost by 4e-4)
    tol = jax.jit(
        lambda lv, iq, e: qpjax.solve_hierarchy(
            lv, iq, e, options=qpjax.SolverOptions(stop_tolerance=1e-8, iterations=80)
        )
    )(levels, ineq, eq)
    assert bool(np.all(tol.converged)) and int(tol.status) == qpjax.Status.SOLUTION_FOUND
    c_ref = qpjax.level_costs(levels, ref[-1])
    np.testing.assert_allclose(qpjax.level_costs(levels, tol.x), c_ref, rtol=1e-4, atol=1e-4)
    few = jax.jit(lambda lv, iq, e: qpjax.solve_hierarchy(lv, iq, e, options=qpjax.SolverOptions(iterations=1)))
    statuses = []
    for seed in range(11, 19):
        levels, ineq, eq = random_hierarchy(0, seed)
        sol = few(levels, ineq, eq)
        statuses.append(int(sol.status))
        if int(sol.status) == qpjax.Status.SOLUTION_FOUND:
            c_ref = qpjax.level_costs(levels, textbook_hierarchy(levels, ineq, eq)[-1].x)
            np.testing.assert_allclose(qpjax.level_costs(levels, sol.x), c_ref, rtol=1e-4, atol=1e-4)
    assert any(s != qpjax.Status.SOLUTION_FOUND for s in statuses), statuses


@pytest.mark.slow
@pytest.mark.timeout(1500)  # six compiles of 2- to 4-level gradients
def test_float32_gradients_of_random_hierarchies_at_active_bounds():
    """jax.grad of r·x w.r.t. every level's target and the box bounds, on random
    hierarchies (2–4 levels, rank-deficient, redundant rows, an equality) whose
    box is tight enough that several bounds are active (often a vertex): the
    float64 gradient matches central finite differences, and over all
    structures float32 is within 5 % of float64 on ≥ 99 % of the problems
    where the two solve to the same point (nearly all: where a degenerate
    level has several optima they may pick different ones, whose gradients
    differ), finite everywhere, and never 1e3× off."""
    B = 64
    within, same_all = [], []
    for structure in range(len(STRUCTURES)):
        probs = []
        for seed in range(B):
            levels, ineq, eq = random_hierarchy(structure, 1000 + seed)
            probs.append((levels, [ineq[0]._replace(h=ineq[0].h * 0.3)], eq))
        stacked = jax.tree.map(lambda *a: np.stack(a), *probs)
        r = np.random.default_rng(structure).normal(size=6)

        def loss(bs, h, levels, ineq, eq):
            levels = [[t._replace(b=b) for t, b in zip(lv, bl)] for lv, bl in zip(levels, bs)]
            sol = qpjax.solve_hierarchy(levels, [ineq[0]._replace(h=h)], eq)
            return jnp.dot(sol.x, r), sol.x

        # one compile per dtype: the finite differences reuse it (and ignore its gradient)
        value_and_grad = jax.jit(jax.vmap(jax.value_and_grad(loss, argnums=(0, 1), has_aux=True)))
        g, x = {}, {}
        for dtype in (np.float64, np.float32):
            levels, ineq, eq = jax.tree.map(lambda a: jnp.asarray(a, dtype), stacked)
            args = ([[t.b for t in lv] for lv in levels], ineq[0].h, levels, ineq, eq)
            (_, x_dtype), grads = value_and_grad(*args)
            flat = jax.tree.leaves(grads)
            g[dtype] = np.concatenate([np.asarray(a, np.float64).reshape(B, -1) for a in flat], axis=1)
            x[dtype] = np.asarray(x_dtype, np.float64)
            if dtype == np.float64:
                leaves, tree = jax.tree.flatten(args[:2])
                rng = np.random.default_rng(structure + 10)
                dirs = [rng.normal(size=np.shape(a)) for a in leaves]
                shifted = lambda e: jax.tree.unflatten(tree, [a + e * d for a, d in zip(leaves, dirs)])
                at = lambda e: np.asarray(value_and_grad(*shifted(e), *args[2:])[0][0])
                fd = (at(1e-6) - at(-1e-6)) / 2e-6
                an = np.sum(g[dtype] * np.concatenate([d.reshape(B, -1) for d in dirs], axis=1), axis=1)
                fd_ok = np.abs(an - fd) <= 0.05 * np.abs(fd) + 1e-4
                assert fd_ok.mean() >= 0.95, (structure, an[~fd_ok], fd[~fd_ok])  # kinks of active-set changes
        g32, g64 = g[np.float32], g[np.float64]
        assert np.all(np.isfinite(g32))
        same = np.max(np.abs(x[np.float32] - x[np.float64]), axis=1) <= 1e-3
        rel = np.linalg.norm(g32 - g64, axis=1) / (np.linalg.norm(g64, axis=1) + 1e-3)
        within.append(rel[same] <= 0.05)
        same_all.append(same)
        assert np.all(np.abs(g32[same]) <= 1e3 * (np.abs(g64[same]) + 1e-3)), structure
    assert np.concatenate(same_all).mean() >= 0.95
    assert np.concatenate(within).mean() >= 0.99, [w.mean() for w in within]


@pytest.mark.parametrize("dtype", [pytest.param(np.float32, marks=pytest.mark.slow), np.float64])
def test_heavily_weighted_redundant_task_against_a_box_is_solved(dtype):
    """A 6-row task on 7 variables, weight 1e2…1e4, its target reachable only with
    the free direction pushed by the box: every level called solved has the
    float64 reference's cost, and in float64 every one is called solved (the
    proximal's pull counted as ``ρ²xᵀ(Q + ρI)⁻¹x``, not ``½ρ‖x‖²``: 45 of 48)."""
    rng = np.random.default_rng(11)
    problems, refs = [], []
    while len(problems) < 48:
        A = rng.normal(size=(6, 7))
        x_star = rng.uniform(-0.8, 0.8, size=7)
        u = np.abs(x_star) + rng.uniform(0.0, 0.3, size=7)  # x_star inside the box
        if np.all(np.abs(np.linalg.pinv(A) @ (A @ x_star)) <= u):
            continue  # the minimum-norm solution fits the box: nothing to push
        w = np.full(6, 10.0 ** rng.uniform(2, 4))
        levels = [[qpjax.LeastSquares(A.astype(dtype), (A @ x_star).astype(dtype), w.astype(dtype))]]
        box = qpjax.Inequality(np.vstack([np.eye(7), -np.eye(7)]).astype(dtype), np.concatenate([u, u]).astype(dtype))
        problems.append((levels, [box]))
        ref = level_optimum(levels, 0, [box])
        assert ref.feasible
        refs.append(ref.cost)
    stacked = jax.tree.map(lambda *a: np.stack(a), *problems)
    sol = jax.jit(jax.vmap(lambda lv, iq: qpjax.solve_hierarchy(lv, iq)))(*stacked)
    solved = np.asarray(sol.num_levels_solved) == 1
    # float32: the free direction's pull is ~ρ‖x‖² of a cost scale of 1e4, above
    # the tolerance where the cost error is not (18 of 48 called solved)
    assert np.sum(solved) >= (48 if dtype == np.float64 else 12), np.sum(solved)
    tol = 1e-3 if dtype == np.float32 else 1e-5
    for i in np.where(solved)[0]:
        (t,) = problems[i][0][0]
        x = np.asarray(sol.x[i], np.float64)
        A, b, w = (np.asarray(a, np.float64) for a in t)
        assert np.sum(w * (A @ x - b) ** 2) - refs[i] <= tol * (1 + refs[i]), i


def _hand_case(name, dtype):
    """The two hierarchies where holding a row active above is wrong, box |x| ≤ 1:
    (a) level 0 min x2² with its own row x1 + x2 ≥ 2, level 1 min x1² (the row
    does not hold on level 1: optimum (0, 1), cost 0); (b) level 0 a task of
    weight 0 and the global row x1 ≥ 0.5, level 1 min (x1 − 1)² (optimum
    x1 = 1, cost 0; level 0's regularisation put x1 on the row)."""
    c = lambda a: np.asarray(a, dtype)
    box = qpjax.Inequality(c(np.vstack([np.eye(2), -np.eye(2)])), c(np.ones(4)))
    if name == "a":
        levels = [
            [qpjax.LeastSquares(c([[0, 1.0]]), c([0.0])), qpjax.Inequality(c([[-1, -1.0]]), c([-2.0]))],
            [qpjax.LeastSquares(c([[1, 0.0]]), c([0.0]))],
        ]
        return levels, [box]
    levels = [[qpjax.LeastSquares(c([[1, 1.0]]), c([0.0]), c(0.0))], [qpjax.LeastSquares(c([[1, 0.0]]), c([1.0]))]]
    return levels, [box, qpjax.Inequality(c([[-1, 0.0]]), c([-0.5]))]


@pytest.mark.parametrize("dtype", [np.float32, pytest.param(np.float64, marks=pytest.mark.slow)])
@pytest.mark.parametrize("case", ["a", "b"])
def test_a_row_active_above_does_not_bind_a_level_that_may_leave_it(case, dtype):
    """Against the textbook reference given the solution qpjax handed level 1
    (and the hand-derived optimum 0): SOLUTION_FOUND with level 1's optimal cost."""
    levels, ineq = _hand_case(case, dtype)
    sol = jax.jit(lambda lv, iq: qpjax.solve_hierarchy(lv, iq))(levels, ineq)
    assert int(sol.status) == qpjax.Status.SOLUTION_FOUND
    lx = np.asarray(sol.level_x, np.float64)
    ref = level_optimum(levels, 1, ineq, handed=lx[0])
    assert ref.feasible and abs(ref.cost) < 1e-12
    cost1 = float(qpjax.level_costs(levels, np.asarray(sol.x, np.float64))[1])
    assert cost1 <= ref.cost + (1e-6 if dtype == np.float32 else 1e-10), cost1
    # level 0 keeps what it achieved
    level0 = level_optimum(levels, 0, ineq)
    c0 = float(qpjax.level_costs(levels, np.asarray(sol.x, np.float64))[0])
    assert c0 <= level0.cost + 1e-5 * (1 + level0.cost)
