"""A small seeded version of ``benchmarks/fuzz.py``: random hierarchies of every
class (bad numbers included) in float32 and float64, every output finite and
every level reported solved in agreement with the textbook float64 reference
given the solution qpjax handed it (``qpjax.testing.fuzz.judge``)."""

import jax
import numpy as np
import pytest

import qpjax
from qpjax.testing.fuzz import CLASSES, STRUCTURES, check, draw, judge, terms
from qpjax.testing.textbook import level_optimum, textbook_hierarchy


@pytest.mark.parametrize("dtype", [np.float32, pytest.param(np.float64, marks=pytest.mark.slow)])
def test_seeded_fuzz_never_claims_a_wrong_answer(dtype):
    rng = np.random.default_rng(2026)
    structure = STRUCTURES[1]  # 6 variables, 2 levels, an equality, a level-local row
    classes = [CLASSES[i % len(CLASSES)] for i in range(72)]
    problems = [draw(structure, c, rng) for c in classes]
    stacked = jax.tree.map(lambda *a: np.stack(a), *[terms(p, dtype) for p in problems])
    sol = jax.jit(jax.vmap(lambda lv, gi, ge: qpjax.solve_hierarchy(lv, gi, ge)))(*stacked)
    x, lx, ls, st = (np.asarray(a) for a in (sol.x, sol.level_x, sol.num_levels_solved, sol.status))
    assert np.all(np.isfinite(x)) and np.all(np.isfinite(lx))
    claims = [check((problems[i], dtype, x[i], ls[i], lx[i])) for i in range(len(problems))]
    failures = [(classes[i], f) for i, (f, _) in enumerate(claims) if f]
    assert not failures, failures
    # a NaN anywhere is never SOLUTION_FOUND (an h of +inf is no constraint and may be)
    has_nan = np.array([any(np.isnan(a).any() for a in jax.tree.leaves(terms(p, np.float64))) for p in problems])
    assert has_nan.sum() >= 3
    assert np.all(st[has_nan] != qpjax.Status.SOLUTION_FOUND)
    plain = np.array([c in ("plain", "saturated", "zero_weight") for c in classes])
    assert np.mean(st[plain] == qpjax.Status.SOLUTION_FOUND) > 0.8


def test_judge_finds_a_wrong_level_below_a_right_one():
    """Level 1 moved off its optimum (level 0 kept): the judge names level 1;
    level 2 optimal given that level 1 is no failure; the exact hierarchy
    passes."""
    rng = np.random.default_rng(7)
    problem = draw(STRUCTURES[3], "plain", rng)  # 5 variables, levels of 2, 2 and 5 rows
    problem["h_box"] = problem["h_box"] + 10.0  # no row active: the check is about costs
    problem["h_gen"] = problem["h_gen"] + 10.0
    levels, ineq, eq = terms(problem, np.float64)
    xs = [o.x for o in textbook_hierarchy(levels, ineq, eq)]
    assert len(xs) == 3
    A0 = np.vstack([problem["levels"][0][0], problem["C"]])
    N = np.linalg.svd(A0)[2][np.linalg.matrix_rank(A0) :].T  # moves that keep level 0 and the equality
    A1, b1, w1 = problem["levels"][1]
    cost1 = lambda x: np.sum(w1 * (A1 @ x - b1) ** 2)
    step = N @ rng.normal(size=N.shape[1])
    x1 = xs[1] + step * np.sqrt(0.05 * (1 + cost1(xs[1])) / (cost1(xs[1] + step) - cost1(xs[1])))
    assert cost1(x1) > 1.01 * cost1(xs[1])  # level 1 wrong by ~5 %
    x2 = level_optimum(levels, 2, ineq, eq, handed=x1).x
    fails = judge(levels, ineq, eq, np.float64, x2, 3, np.stack([xs[0], x1, x2]))
    assert fails and all(f.startswith("level 1") for f in fails), fails
    assert not judge(levels, ineq, eq, np.float64, xs[2], 3, np.stack(xs))
