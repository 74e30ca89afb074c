"""Freezing the strongly active rows of a solved level (``SolverOptions.freeze_active``),
on and off: solved fraction, agreement with the float64 reference and time.

Problems: the Panda controllers of ``qpjax.scenarios`` (2 levels: TCP pose >
posture; 3 levels: position > orientation > posture; joint position and
velocity limits; float32, 20 iterations a level) on its random states at batch
1024, and the same with the TCP targets moved 0.5 m away (level 0 saturates
the velocity limits). For every problem reported solved, the costs are
judged level by level against the textbook float64 reference given the
solution qpjax handed it (``qpjax.testing.fuzz.judge``: 1e-3 relative).

    python -m benchmarks.active_freezing
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

import qpjax
from benchmarks.common import environment, markdown_table, save, time_jax
from qpjax.scenarios import panda_controller, panda_inputs
from qpjax.testing.fuzz import judge

B = 1024


def run(levels, freeze, shift):
    _, c = panda_controller(levels)
    c.options = dataclasses.replace(c.options, freeze_active=freeze)
    params, data = panda_inputs(c, B)
    if shift:
        params["reach"] = params["reach"]._replace(
            position_target=params["reach"].position_target + jnp.asarray([0.5, 0.3, 0.2])
        )
    solve = jax.jit(jax.vmap(c.solve))
    compile_s, run_s = time_jax(solve, params, data, repeats=5)
    H = jax.jit(jax.vmap(c.hierarchy))(params, data)
    sol = jax.jit(jax.vmap(lambda h: qpjax.solve_hierarchy(*h, options=c.options)))(H)
    st = np.asarray(sol.status)
    worse = 0
    for i in np.where(st != 2)[0]:
        hi = jax.tree.map(lambda a: np.asarray(a[i]), H)
        x, k, lx = np.asarray(sol.x[i]), int(sol.num_levels_solved[i]), np.asarray(sol.level_x[i])
        worse += bool(judge(hi.levels, hi.inequalities, hi.equalities, np.float32, x, k, lx))
    row = dict(
        controller=f"{levels}{' far targets' if shift else ''}",
        freeze_active=freeze,
        solved=float(np.mean(st == 0)),
        level_solved=np.asarray(sol.level_solved).mean(0).round(4).tolist(),
        solved_but_worse=worse,
        us_per_solve=run_s / B * 1e6,
        compile_s=compile_s,
    )
    print(row, flush=True)
    return row


def main(argv=None):
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args(argv)
    rows = [
        run(levels, freeze, shift) for levels in ("2L", "3L") for shift in (False, True) for freeze in (False, True)
    ]
    env = environment()
    lines = [
        "# Freezing strongly active rows",
        "",
        f"{env['device']}, {env['date']}; `benchmarks/active_freezing.py`, batch {B}, float32. "
        "`solved but worse`: a level reported solved whose cost is more than 1e-3 (relative) above the "
        "textbook float64 optimum given the level above, or that violates a row.",
        "",
    ]
    lines += markdown_table(
        rows,
        [
            ("controller", "controller", "s"),
            ("freeze_active", "freeze_active", ""),
            ("solved", "solved", ".4f"),
            ("per level", "level_solved", ""),
            ("solved but worse", "solved_but_worse", "d"),
            ("µs per solve", "us_per_solve", ".1f"),
            ("compile s", "compile_s", ".1f"),
        ],
    )
    save("active_freezing", {"environment": env, "rows": rows}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
