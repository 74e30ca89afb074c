"""A small seeded version of ``benchmarks/fuzz.py``: random hierarchies of every
class (bad numbers included) in float32 and float64, every output finite and
every level reported solved in agreement with the float64 reference."""

import jax
import numpy as np
import pytest

import qpjax
from qpjax.testing.fuzz import CLASSES, STRUCTURES, check, draw, terms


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
