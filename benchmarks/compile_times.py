"""Compile time of the level solve: tracing and XLA compilation, measured apart.

Rows: the null-space decomposition of :mod:`qpjax.solver.nullspace` alone, at
the stack sizes the Panda controllers freeze (``r`` rows of ``n = 7``:
one 6-row pose level, two levels, a level plus its frozen active rows, the
largest 3-level stack), and the Panda controllers of ``benchmarks/peers.py``
(``jit(vmap(controller.solve))`` at batch 1024, float32; with ``--grad`` also
the gradient of a scalar of the command through the whole hierarchy).
First-call times on a fresh function: nothing is cached between rows.

    python -m benchmarks.compile_times [--grad]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import environment, markdown_table, save
from qpjax.scenarios import panda_controller, panda_inputs
from qpjax.solver import nullspace

B = 1024
STACKS = [(6, 7), (12, 7), (13, 7), (20, 7), (27, 7)]


def lower_and_compile(fn, *args) -> dict:
    """Seconds to trace (``lower``) and to compile a fresh ``jax.jit(fn)``."""
    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    t1 = time.perf_counter()
    lowered.compile()
    t2 = time.perf_counter()
    return {"trace_s": t1 - t0, "compile_s": t2 - t1, "total_s": t2 - t0}


def decompose_rows() -> list[dict]:
    rng = np.random.default_rng(0)
    rows = []
    for r, n in STACKS:
        F = jnp.asarray(rng.normal(size=(r, n)), jnp.float32)
        row = {"what": f"nullspace.decompose {r}×{n}", **lower_and_compile(lambda F: nullspace.decompose(F, 1e-5), F)}
        print(row, flush=True)
        rows.append(row)
    return rows


def controller_rows(grad: bool) -> list[dict]:
    rows = []
    for levels in ("1L", "2L", "3L", "2L-torque"):
        _, c = panda_controller(levels)
        params, data = panda_inputs(c, B)
        row = {"what": f"Panda {levels}, batch {B}", **lower_and_compile(jax.vmap(c.solve), params, data)}
        print(row, flush=True)
        rows.append(row)
        if grad:
            out = "joint_force" if levels.endswith("torque") else "joint_velocity"
            loss = lambda p, d, out=out: jnp.sum(getattr(jax.vmap(c.solve)(p, d), out))
            row = {"what": f"Panda {levels}, batch {B}, gradient", **lower_and_compile(jax.grad(loss), params, data)}
            print(row, flush=True)
            rows.append(row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grad", action="store_true", help="also the controllers' gradients")
    args = ap.parse_args(argv)
    rows = decompose_rows() + controller_rows(args.grad)
    env = environment()
    lines = [
        "# Compile times",
        "",
        f"{env['device']} ({env['cpu_count']} cores), {env['date']}; `python -m benchmarks.compile_times"
        f"{' --grad' if args.grad else ''}`. Seconds on a fresh function; float32.",
        "",
    ]
    lines += markdown_table(
        rows,
        [
            ("what", "what", "s"),
            ("trace s", "trace_s", ".2f"),
            ("compile s", "compile_s", ".2f"),
            ("total s", "total_s", ".2f"),
        ],
    )
    save("compile_times", {"environment": env, "rows": rows}, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
