"""Random hierarchies of a few fixed structures (so that each compiles once)."""

import numpy as np

import qpjax

N = 6
# each structure: (levels as lists of (rows, rank or None)), n_eq, box?
STRUCTURES = [
    ([[(3, None)], [(N, None)]], 0),  # task over posture
    ([[(2, None), (3, 2)], [(4, 2)], [(N, None)]], 1),  # rank-deficient, equality
    ([[(4, None)], [(4, None)], [(3, None)], [(N, None)]], 0),  # redundant: 11 rows above the last
]


def random_hierarchy(structure_index, seed, dtype=np.float64, redundant=True, row_weights=None):
    """A feasible hierarchy: box |x| <= u, equalities C x = C x0 with x0 in the box.

    Conflicting tasks (random targets), rank-deficient Jacobians, a task that
    repeats rows of a higher one (redundant), and box bounds tight enough to be
    active."""
    rng = np.random.default_rng(seed)
    spec, n_eq = STRUCTURES[structure_index]
    levels, earlier = [], []
    for lv in spec:
        terms = []
        for rows, rank in lv:
            if rank is None:
                A = rng.normal(size=(rows, N))
            else:
                A = rng.normal(size=(rows, rank)) @ rng.normal(size=(rank, N))
            if redundant and earlier and rows >= 2:
                A[0] = earlier[-1][0]  # a row already fixed by a higher level
            b = rng.normal(size=rows) * 2.0
            # per-row weights on structures 0 and 2, one weight a term on 1 (by default): one
            # pytree shape a structure, so a test module compiles each structure once
            per_row = (structure_index != 1) if row_weights is None else row_weights
            w = rng.uniform(0.2, 3.0, size=rows) if per_row else rng.uniform(0.2, 3.0)
            terms.append(qpjax.LeastSquares(A.astype(dtype), b.astype(dtype), np.asarray(w, dtype)))
            earlier.append(A)
        levels.append(terms)
    u = rng.uniform(0.3, 1.0, size=N)
    ineq = [qpjax.Inequality(np.vstack([np.eye(N), -np.eye(N)]).astype(dtype), np.concatenate([u, u]).astype(dtype))]
    eq = []
    if n_eq:
        C = rng.normal(size=(n_eq, N))
        x0 = rng.uniform(-0.5, 0.5, size=N) * u
        eq = [qpjax.Equality(C.astype(dtype), (C @ x0).astype(dtype))]
    return levels, ineq, eq
