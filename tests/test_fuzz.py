"""A small seeded version of ``benchmarks/fuzz.py``: random hierarchies of every
class (bad numbers included) in float32 and float64, every output finite and
every level reported solved in agreement with the float64 reference."""

import jax
import numpy as np
import pytest

import qpjax
from qpjax.testing.fuzz import CLASSES, STRUCTURES, check, draw, terms
from qpjax.testing.reference import reference_hierarchy


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_seeded_fuzz_never_claims_a_wrong_answer(dtype):
    rng = np.random.default_rng(2026)
    structure = STRUCTURES[1]  # 6 variables, 2 levels, an equality, a level-local row
    classes = [CLASSES[i % len(CLASSES)] for i in range(70)]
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
    assert np.mean(st[~has_nan] == qpjax.Status.SOLUTION_FOUND) > 0.5


# Reported SOLUTION_FOUND with a level cost far above the float64 reference's, in
# a 100 k fuzz run before the duality-gap test of a level's status:
# (structure, seed, index, dtype); the class is cost_scale, row_scale or plain.
RECORDED_FALSE_CLAIMS = [
    (0, 0, 1194, np.float32),  # cost 1.36 vs 1.5e-22
    (1, 1000, 694, np.float32),  # cost 0.0997 vs 5.5e-15
    (2, 2000, 324, np.float32),  # rows ×1e-3…1e3: cost 0.0461 vs 9.4e-18
    (2, 2000, 398, np.float32),  # cost 0.00781 vs 0.00143
    (4, 4000, 773, np.float32),  # 4 levels: cost 11.31 vs 11.26
    (1, 1000, 149, np.float64),  # level 1: 3.5e-5 above the exact reference, within 1e-5 given level 0
]


def _replay(structure, seed, index, batch=512):
    """The problem ``benchmarks/fuzz.py`` drew at ``index`` of ``structure`` (same generator, same batches)."""
    rng = np.random.default_rng(seed)
    drawn = []
    while len(drawn) <= index:
        classes = rng.choice(CLASSES, size=batch)
        drawn += [draw(STRUCTURES[structure], c, rng) for c in classes]
    return drawn[index]


@pytest.mark.slow
def test_recorded_false_claims_are_no_longer_claimed():
    solve = {dt: jax.jit(lambda lv, gi, ge: qpjax.solve_hierarchy(lv, gi, ge)) for dt in (np.float32, np.float64)}
    for structure, seed, index, dtype in RECORDED_FALSE_CLAIMS:
        problem = _replay(structure, seed, index)
        sol = solve[dtype](*terms(problem, dtype))
        fails, _ = check((problem, dtype, np.asarray(sol.x), sol.num_levels_solved, np.asarray(sol.level_x)))
        assert not fails, (structure, index, fails)


def test_check_judges_every_level_below_a_worse_one_given_the_level_above():
    """A level-1 point off its optimum (level 0 kept), and a level 2 optimal given
    it: judged given the levels above, level 2 is right and level 1 is not."""
    rng = np.random.default_rng(7)
    problem = draw(STRUCTURES[3], "plain", rng)  # 5 variables, levels of 2, 2 and 5 rows
    problem["h_box"] = problem["h_box"] + 10.0  # no row active: the check is about costs
    problem["h_gen"] = problem["h_gen"] + 10.0
    levels, ineq, eq = terms(problem, np.float64)
    xs, ok = reference_hierarchy(levels, ineq, eq)
    assert all(ok)
    A0 = np.vstack([problem["levels"][0][0], problem["C"]])
    N = np.linalg.svd(A0)[2][np.linalg.matrix_rank(A0) :].T  # moves that keep level 0 and the equality
    A1, b1, w1 = problem["levels"][1]
    cost1 = lambda x: np.sum(w1 * (A1 @ x - b1) ** 2)
    step = N @ rng.normal(size=N.shape[1])
    x1 = xs[1] + step * np.sqrt(0.05 * (1 + cost1(xs[1])) / (cost1(xs[1] + step) - cost1(xs[1])))
    assert cost1(x1) > 1.01 * cost1(xs[1])  # level 1 wrong by ~5 %
    given, ok = reference_hierarchy(levels, ineq, eq, frozen_at=[xs[0], x1])
    assert all(ok)
    level_x = np.stack([xs[0], x1, given[2]])
    fails, _ = check((problem, np.float64, given[2], 3, level_x))
    assert fails and fails[0].startswith("level 1"), fails
    # the same levels with level 1 optimal: level 2 given it is no failure
    fails, _ = check((problem, np.float64, xs[2], 3, np.stack(xs)))
    assert not fails, fails
