"""Compile time of the controllers beside ``mjx.step`` of the same model:
tracing, lowering and XLA compilation, measured apart.

Rows: ``jit(vmap(mjx.step))`` of the Panda (the controllers' device model, batch
1024), the Panda controllers of ``benchmarks/peers.py``
(``jit(vmap(controller.solve))`` at batch 1024, float32; with ``--grad`` also
the gradient of a scalar of the command through the whole hierarchy), and the
null-space decomposition of :mod:`qpjax.solver.nullspace` alone at the stack
sizes the Panda controllers freeze. Columns: ``trace`` (Python to jaxpr),
``lower`` (jaxpr to StableHLO), ``compile`` (XLA), their total and its ratio to
``mjx.step``'s, the jaxpr's equation count (nested ones included), and the
compiled function's run time per environment (the median of repeated calls:
what a compile-time lever costs at run time, in the same run). With
``--breakdown`` XLA compiles each controller again at backend optimisation
level 0: what that takes is XLA's HLO passes and unoptimised code generation,
the rest of ``compile`` is LLVM's optimisation; it also counts each controller's
equations by the qpjax module that emitted them. Every row is a fresh function
and JAX's persistent compilation cache is off for the run.

    python -m benchmarks.compile_times [--grad] [--breakdown] [--levels 2L 3L] [--batch 16384]
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from benchmarks.common import environment, markdown_table, save, time_jax
from qpjax.scenarios import panda_controller, panda_inputs
from qpjax.solver import nullspace

B = 1024  # the default batch
STACKS = [(6, 7), (12, 7), (13, 7), (20, 7), (27, 7)]


def _all_equations(jaxpr):
    """Every equation of ``jaxpr`` and of every jaxpr nested in its equations' params."""
    for eqn in jaxpr.eqns:
        yield eqn
        for p in eqn.params.values():
            for q in p if isinstance(p, (tuple, list)) else (p,):
                inner = getattr(q, "jaxpr", q)
                if hasattr(inner, "eqns"):
                    yield from _all_equations(inner)


def count_equations(jaxpr) -> int:
    """Equations of ``jaxpr``, nested ones included."""
    return sum(1 for _ in _all_equations(jaxpr))


def _source(eqn) -> str:
    """The qpjax (or envs) module whose code emitted ``eqn``: its innermost frame there."""
    tb = eqn.source_info.traceback
    for frame in tb.frames if tb is not None else ():
        for root in ("/qpjax/", "/envs/"):
            if root in frame.file_name:
                return root.strip("/") + "/" + frame.file_name.rsplit(root, 1)[1]
    return "elsewhere (jax's own functions, mjx)"


def equations_by_source(jaxpr) -> dict:
    """Equations of ``jaxpr`` (nested ones included) per source module of :func:`_source`."""
    counts: dict = {}
    for eqn in _all_equations(jaxpr):
        key = _source(eqn)
        counts[key] = counts.get(key, 0) + 1
    return counts


def timed_compile(fn, *args):
    """``(row, traced, lowered, compiled)`` of a fresh ``jax.jit(fn)``: ``row`` the
    seconds to trace, lower and compile it and its jaxpr's equation count."""
    t0 = time.perf_counter()
    traced = jax.jit(fn).trace(*args)
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    row = {
        "trace_s": t1 - t0,
        "lower_s": t2 - t1,
        "compile_s": t3 - t2,
        "total_s": t3 - t0,
        "equations": count_equations(traced.jaxpr.jaxpr),
    }
    return row, traced, lowered, compiled


def lower_and_compile(fn, *args, batch: int = 1, breakdown: bool = False) -> dict:
    """Seconds to trace, lower and compile a fresh ``jax.jit(fn)`` and µs per
    environment of a call (``batch`` of them); with ``breakdown``, also to
    compile it at XLA backend optimisation level 0."""
    row, traced, lowered, compiled = timed_compile(fn, *args)
    row["run_us_per_env"] = time_jax(compiled, *args, repeats=5)[1] / batch * 1e6
    if breakdown:
        row["by_source"] = dict(sorted(equations_by_source(traced.jaxpr.jaxpr).items(), key=lambda kv: -kv[1]))
        t = time.perf_counter()
        lowered.compile(compiler_options={"xla_backend_optimization_level": 0})
        row["compile_o0_s"] = time.perf_counter() - t
        row["llvm_optimisation_s"] = row["compile_s"] - row["compile_o0_s"]
    return row


def decompose_rows() -> list[dict]:
    rng = np.random.default_rng(0)
    rows = []
    for r, n in STACKS:
        F = jnp.asarray(rng.normal(size=(r, n)), jnp.float32)
        row = {"what": f"nullspace.decompose {r}×{n}", **lower_and_compile(lambda F: nullspace.decompose(F, 1e-5), F)}
        print(row, flush=True)
        rows.append(row)
    return rows


def mjx_step_row(batch: int) -> dict:
    _, c = panda_controller("1L")
    _, data = panda_inputs(c, batch)
    step = jax.vmap(mjx.step, in_axes=(None, 0))
    row = {"what": f"mjx.step Panda, batch {batch}", **lower_and_compile(step, c.mjx_model, data, batch=batch)}
    print(row, flush=True)
    return row


def controller_rows(levels_list, batch: int, grad: bool, breakdown: bool) -> list[dict]:
    rows = []
    for levels in levels_list:
        _, c = panda_controller(levels)
        params, data = panda_inputs(c, batch)
        row = {
            "what": f"Panda {levels}, batch {batch}",
            **lower_and_compile(jax.vmap(c.solve), params, data, batch=batch, breakdown=breakdown),
        }
        print(row, flush=True)
        rows.append(row)
        if grad:
            out = "joint_force" if levels.endswith("torque") else "joint_velocity"
            loss = lambda p, d, out=out: jnp.sum(getattr(jax.vmap(c.solve)(p, d), out))
            row = {
                "what": f"Panda {levels}, batch {batch}, gradient",
                **lower_and_compile(jax.grad(loss), params, data, batch=batch),
            }
            print(row, flush=True)
            rows.append(row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grad", action="store_true", help="also the controllers' gradients")
    ap.add_argument("--breakdown", action="store_true", help="also XLA at optimisation level 0 (LLVM's share)")
    ap.add_argument("--levels", nargs="+", default=["1L", "2L", "3L", "2L-torque"], help="Panda controllers")
    ap.add_argument("--batch", type=int, default=B, help="environments a call")
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_compilation_cache", False)  # fresh compiles, not the persistent cache's
    jax.jit(lambda x: x + 1).lower(1.0).compile()  # XLA's one-off start-up, charged to no row
    step = mjx_step_row(args.batch)
    rows = [step] + controller_rows(args.levels, args.batch, args.grad, args.breakdown) + decompose_rows()
    for r in rows:
        r["vs_mjx_step"] = r["total_s"] / step["total_s"]
    env = environment()
    lines = [
        "# Compile times",
        "",
        f"{env['device']} ({env['cpu_count']} cores), {env['date']}; `python -m benchmarks.compile_times "
        f"{' '.join(argv if argv is not None else sys.argv[1:])}`. Seconds on a fresh function (no persistent "
        "cache); float32.",
        "",
    ]
    columns = [
        ("what", "what", "s"),
        ("trace s", "trace_s", ".2f"),
        ("lower s", "lower_s", ".2f"),
        ("compile s", "compile_s", ".2f"),
        ("total s", "total_s", ".2f"),
        ("× mjx.step", "vs_mjx_step", ".2f"),
        ("jaxpr equations", "equations", "d"),
        ("run µs / env", "run_us_per_env", ".2f"),
    ]
    if args.breakdown:
        columns += [("XLA at O0 s", "compile_o0_s", ".2f"), ("LLVM optimisation s", "llvm_optimisation_s", ".2f")]
    lines += markdown_table(rows, columns)
    sourced = [r for r in rows if "by_source" in r]
    if sourced:
        sources = list(dict.fromkeys(k for r in sourced for k in r["by_source"]))
        lines += ["", "jaxpr equations by the module that emitted them:", ""]
        lines += markdown_table(
            [{"module": k, **{r["what"]: r["by_source"].get(k, 0) for r in sourced}} for k in sources],
            [("module", "module", "s")] + [(r["what"], r["what"], "d") for r in sourced],
        )
    save("compile_times", {"environment": env, "rows": rows}, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
