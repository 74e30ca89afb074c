"""The textbook hierarchy reference (qpjax.testing.textbook) against values derived by hand
and against scipy.optimize."""

import numpy as np
import pytest
from scipy.linalg import orth
from scipy.optimize import minimize

from qpjax.solver.terms import Equality, Inequality, LeastSquares, Linear
from qpjax.testing.textbook import level_cost, level_optimum, textbook_hierarchy


def box(n: int, u: float = 1.0, dtype=np.float64) -> Inequality:
    """|x_i| <= u."""
    return Inequality(np.vstack([np.eye(n), -np.eye(n)]).astype(dtype), np.full(2 * n, u, dtype))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_level_own_row_holds_on_its_level_only(dtype):
    levels = [
        [LeastSquares(np.array([[0.0, 1.0]], dtype), np.zeros(1, dtype)), Inequality(-np.ones((1, 2), dtype), [-2.0])],
        [LeastSquares(np.array([[1.0, 0.0]], dtype), np.zeros(1, dtype))],
    ]
    # level 0: x1 + x2 >= 2 in the box leaves only (1, 1), so min x2² = 1
    top = level_optimum(levels, 0, [box(2, dtype=dtype)])
    assert top.feasible and top.cost == pytest.approx(1.0, abs=1e-8)
    np.testing.assert_allclose(top.x, [1.0, 1.0], atol=1e-6)
    # level 1: x2 = 1 frozen, x1 + x2 >= 2 gone, so min x1² = 0 at (0, 1)
    low = level_optimum(levels, 1, [box(2, dtype=dtype)], handed=np.array([1.0, 1.0], dtype))
    assert low.feasible and low.cost == pytest.approx(0.0, abs=1e-8)
    np.testing.assert_allclose(low.x, [0.0, 1.0], atol=1e-6)


def test_zero_weight_task_is_still_frozen():
    ineqs = [box(2), Inequality(np.array([[-1.0, 0.0]]), np.array([-0.5]))]
    levels = [[LeastSquares(np.array([[1.0, 1.0]]), np.zeros(1), 0.0)], [LeastSquares(np.array([[1.0, 0.0]]), [1.0])]]
    assert level_optimum(levels, 0, ineqs).cost == pytest.approx(0.0, abs=1e-12)  # weight 0: every point costs 0
    # x1 + x2 = 0.5 frozen: x1 = 1, x2 = -0.5 is in the box and meets x1 >= 0.5, so (x1 - 1)² = 0
    low = level_optimum(levels, 1, ineqs, handed=np.array([0.5, 0.0]))
    assert low.feasible and low.cost == pytest.approx(0.0, abs=1e-8)
    np.testing.assert_allclose(low.x, [1.0, -0.5], atol=1e-6)


def test_saturated_task_pins_a_box_corner():
    levels = [[LeastSquares(np.array([[1.0, 1.0]]), [10.0])], [LeastSquares(np.array([[1.0, -1.0]]), [5.0])]]
    # level 0: x1 + x2 <= 2 in the box, so (2 - 10)² = 64 at (1, 1); level 1: x1 + x2 = 2 leaves only (1, 1): (0 - 5)²
    top, low = textbook_hierarchy(levels, [box(2)])
    assert top.feasible and top.cost == pytest.approx(64.0, rel=1e-9)
    assert low.feasible and low.cost == pytest.approx(25.0, rel=1e-7)
    np.testing.assert_allclose(low.x, [1.0, 1.0], atol=1e-6)
    assert level_optimum(levels, 1, [box(2)], handed=[1.0, 1.0]).cost == pytest.approx(25.0, rel=1e-7)


def test_global_equality_and_linear_lowest_level():
    simplex = [Inequality(-np.eye(3), np.zeros(3))], [Equality(np.ones((1, 3)), [1.0])]
    levels = [[LeastSquares(np.array([[1.0, -1.0, 0.0]]), [0.0])], [Linear(np.array([-1.0, 0.0, 0.0]))]]
    # level 0: x1 = x2 is reachable on the simplex (cost 0); level 1: x3 = 1 - 2 x1 >= 0, min -x1 = -1/2 at (½, ½, 0)
    top, low = textbook_hierarchy(levels, *simplex)
    assert top.feasible and top.cost == pytest.approx(0.0, abs=1e-10)
    assert low.feasible and low.cost == pytest.approx(-0.5, abs=1e-8)
    np.testing.assert_allclose(low.x, [0.5, 0.5, 0.0], atol=1e-6)
    assert level_cost(levels[1], low.x) == low.cost


def scipy_level_cost(levels, k, ineqs, handed, starts) -> float:
    """The same level by SLSQP from several starts: the lowest cost of the feasible results."""
    G, h = np.vstack([t.G for t in ineqs]), np.concatenate([t.h for t in ineqs])
    h = h if handed is None else np.maximum(h, G @ handed)  # global rows relaxed to hold at the handed point
    cons = [{"type": "ineq", "fun": lambda x: h - G @ x, "jac": lambda x: -G}]
    frozen = [t.A for j in range(k) for t in levels[j]]
    if frozen:
        A = orth(np.vstack(frozen).T).T  # the same affine set without redundant rows, which SLSQP cannot take
        cons.append({"type": "eq", "fun": lambda x: A @ (x - handed), "jac": lambda x: A})
    costs = []
    for x0 in starts:
        res = minimize(lambda x: level_cost(levels[k], x), x0, method="SLSQP", constraints=cons, tol=1e-13)
        feasible = np.all(G @ res.x - h <= 1e-8) and (not frozen or np.allclose(A @ (res.x - handed), 0, atol=1e-8))
        if res.success and feasible:
            costs.append(res.fun)
    assert costs
    return min(costs)


@pytest.mark.parametrize("seed", range(6))
def test_random_hierarchy_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    n = 4
    ineqs = [box(n, 0.6), Inequality(rng.normal(size=(2, n)), np.full(2, 0.5))]
    A0 = rng.normal(size=(2, n))
    levels = [
        [LeastSquares(A0, 4 * rng.normal(size=2), np.array([1.0, 0.5]))],  # targets out of reach: the box is active
        [LeastSquares(np.vstack([A0[:1], rng.normal(size=(1, n))]), rng.normal(size=2))],  # repeats a row above
        [LeastSquares(np.eye(n), rng.normal(size=n), 0.1)],
    ]
    starts = [np.zeros(n), *rng.uniform(-0.5, 0.5, size=(4, n))]
    ref = textbook_hierarchy(levels, ineqs)
    assert len(ref) == 3 and all(r.feasible for r in ref)
    G, h = np.vstack([t.G for t in ineqs]), np.concatenate([t.h for t in ineqs])
    assert np.sum(G @ ref[-1].x - h > -1e-7) >= 2  # the constraints matter
    for k, r in enumerate(ref):
        handed = ref[k - 1].x if k else None
        assert r.cost == pytest.approx(scipy_level_cost(levels, k, ineqs, handed, [*starts, r.x]), rel=1e-6, abs=1e-8)


def test_infeasible_level_stops_the_hierarchy():
    task = LeastSquares(np.eye(2), np.zeros(2))
    levels = [[task, Inequality(np.array([[-1.0, 0.0]]), [-2.0])], [task]]
    # x1 >= 2 lies outside the box |x| <= 1
    out = textbook_hierarchy(levels, [box(2)])
    assert len(out) == 1 and not out[0].feasible
    # x1 = 0 and x1 = 1 cannot both hold
    eqs = [Equality(np.array([[1.0, 0.0]]), [0.0]), Equality(np.array([[1.0, 0.0]]), [1.0])]
    assert not level_optimum([[task]], 0, equalities=eqs).feasible
