"""The level solve as one Pallas kernel (``SolverOptions(backend="pallas")``) beside
the XLA path (``backend="ipm"``), in the shipped controllers, same run, same inputs.

Rows, float32, ``jit(vmap(controller.solve))`` from ``qpos`` (kinematics included):

* ``panda-1L``, ``panda-2L``: the Panda velocity controllers of :mod:`qpjax.scenarios`
  (pose + posture on one level; pose > posture), joint position and velocity limits;
* ``rov-2L``: the ROV's thruster allocation (attitude > motion, thrust limits);
* ``mjx.step``: one physics step of the Panda at the same batch (the ratio);
* ``panda-2L grad``: ``grad`` of the batch's ``Σ q̇²`` w.r.t. the params (fwd+bwd / fwd).

Each kernel row also says how far its commands and per-level task errors are
from the XLA path's at the same batch (relative to ``max(1, |value|)``; the ROV's
thrust is unique only up to the actuation's null space, its task errors are) and
whether the statuses are the same. Batches 1024 … 262144 on a GPU (1024 on a CPU, where
the kernel runs in Pallas interpret mode: a check, not a timing).

    python -m benchmarks kernel [--batches 1024 16384 65536 262144] [--scenarios panda-2L rov-2L]
"""

from __future__ import annotations

import argparse
import os
import traceback

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402

from benchmarks.common import (  # noqa: E402
    THROUGHPUT_COLUMNS,
    environment,
    markdown_table,
    save,
    throughput_row,
    time_jax,
)
from qpjax import scenarios  # noqa: E402

BACKENDS = ("ipm", "pallas")


def _controller(name, backend):
    if name == "rov-2L":
        return scenarios.rov_controller(backend=backend)[1]
    return scenarios.panda_controller(name.split("-")[1], backend=backend)[1]


def _inputs(name, controller, batch):
    if name == "rov-2L":
        return scenarios.rov_inputs(controller, batch)
    return scenarios.panda_inputs(controller, batch)


def _command(out):
    """The command fields of a controller's output that are on."""
    fields = ("joint_velocity", "joint_force", "thrust")
    return [np.asarray(getattr(out, f)) for f in fields if getattr(out, f, None) is not None]


def controller_rows(name, batches):
    rows = []
    ctrl = {b: _controller(name, b) for b in BACKENDS}
    solve = {b: jax.jit(jax.vmap(ctrl[b].solve)) for b in BACKENDS}
    for B in batches:
        params, data = _inputs(name, ctrl["ipm"], B)
        out = {}
        for b in BACKENDS:
            try:
                row = throughput_row(f"{name} ({b})", solve[b], params, data, batch=B)
            except Exception as e:  # noqa: BLE001  (a kernel that fails to build is a result)
                traceback.print_exc()
                rows.append(dict(system=f"{name} ({b})", batch=B, error=f"{type(e).__name__}: {e}"[:400]))
                yield rows
                continue
            out[b] = solve[b](params, data)
            if b == "pallas" and "ipm" in out:
                ref, got = out["ipm"], out["pallas"]
                rel = lambda g, r: float(np.max(np.abs(g - r) / np.maximum(1.0, np.abs(r))))
                diff = max(rel(g, r) for g, r in zip(_command(got), _command(ref)))
                row.update(
                    max_command_diff=diff,
                    max_task_error_diff=rel(np.asarray(got.task_error), np.asarray(ref.task_error)),
                    same_status=bool(np.array_equal(np.asarray(got.status), np.asarray(ref.status))),
                )
            rows.append(row)
            yield rows
        del out


def grad_rows(batch):
    rows = []
    for b in BACKENDS:
        c = _controller("panda-2L", b)
        params, data = _inputs("panda-2L", c, batch)
        fwd = jax.jit(lambda p, d, c=c: jnp.sum(jax.vmap(c.solve)(p, d).joint_velocity ** 2))
        fwd_bwd = jax.jit(jax.grad(lambda p, d, c=c: jnp.sum(jax.vmap(c.solve)(p, d).joint_velocity ** 2)))
        _, f_s = time_jax(fwd, params, data, repeats=5)
        gc_s, g_s = time_jax(fwd_bwd, params, data, repeats=5)
        row = dict(system=f"panda-2L grad ({b})", batch=batch, compile_s=gc_s, run_s=g_s)
        row.update(solves_per_s=batch / g_s, us_per_solve=g_s / batch * 1e6, fwd_bwd_over_fwd=g_s / f_s)
        print(row, flush=True)
        rows.append(row)
        yield rows


def tile_rows(batch, tiles):
    """The kernel's problems per program and warps per program, swept on the 2-level Panda."""
    from qpjax.solver import pallas_ipm

    rows = []
    c = _controller("panda-2L", "pallas")
    params, data = _inputs("panda-2L", c, batch)
    for block, warps in tiles:
        pallas_ipm.BLOCK, pallas_ipm.NUM_WARPS = block, warps
        name = f"panda-2L (pallas, block {block}, {warps} warps)"
        try:
            row = throughput_row(name, jax.jit(jax.vmap(c.solve)), params, data, batch=batch)
        except Exception as e:  # noqa: BLE001
            traceback.print_exc()
            row = dict(system=name, batch=batch, error=f"{type(e).__name__}: {e}"[:400])
        rows.append(row)
        yield rows
    pallas_ipm.BLOCK, pallas_ipm.NUM_WARPS = 32, 1


def step_rows(batches):
    c = _controller("panda-2L", "ipm")
    step = jax.jit(jax.vmap(lambda d: mjx.step(c.mjx_model, d)))
    return [throughput_row("mjx.step", step, _inputs("panda-2L", c, B)[1], batch=B) for B in batches]


TILES = [(16, 1), (64, 1), (64, 2), (128, 4)]  # (problems, warps) per program; (32, 1) is the default
COLUMNS = THROUGHPUT_COLUMNS + [
    ("solved", "solved_fraction", ".3f"),
    ("max command diff vs XLA", "max_command_diff", ".1e"),
    ("max task error diff", "max_task_error_diff", ".1e"),
    ("same status", "same_status", ""),
    ("fwd+bwd / fwd", "fwd_bwd_over_fwd", ".2f"),
    ("error", "error", "s"),
]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="+", default=None)
    ap.add_argument("--scenarios", nargs="+", default=["panda-2L", "rov-2L", "panda-1L"])
    args = ap.parse_args(argv)
    gpu = jax.devices()[0].platform == "gpu"
    batches = args.batches or ([1024, 16384, 65536, 262144] if gpu else [1024])
    env = environment()
    rows: list[dict] = []

    def flush():  # after every measurement: a run stopped at its time limit keeps what it measured
        lines = [
            f"# The level solve as one Pallas kernel ({env['device']}, jax {env['versions'].get('jax')}, "
            f"{env['date']})",
            "",
            '`benchmarks/kernel_throughput.py`: the shipped controllers with `backend="pallas"` beside '
            '`backend="ipm"` (XLA), float32, same inputs; kinematics included.',
            "",
            *markdown_table(rows, COLUMNS),
            "",
        ]
        save("kernel_throughput", {"environment": env, "results": rows}, "\n".join(lines), quiet=True)

    for name in args.scenarios:
        # the full sweep on the 2-level Panda, the middle of it elsewhere (one GPU call's time)
        sweep = batches if name == "panda-2L" or not gpu or args.batches else [16384, 65536]
        for done in controller_rows(name, sweep):
            rows[:] = [r for r in rows if not r["system"].startswith(name + " (")] + done
            flush()
    rows += step_rows(batches)
    flush()
    for part in (grad_rows(16384 if gpu else batches[0]), tile_rows(16384 if gpu else batches[0], TILES)):
        base = len(rows)
        for done in part:
            rows[base:] = done
            flush()


if __name__ == "__main__":
    main()
