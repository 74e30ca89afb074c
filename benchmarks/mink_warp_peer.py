"""mink-warp's constrained solver beside qpjax's 2-level controller, same scene, same run.

mink-warp (``mink_warp`` 0.1, on MuJoCo Warp) solves one weighted level — a
``FrameTask`` on the Panda's ``tcp`` site (position and orientation cost 1) plus a
``PostureTask`` (cost 0.1) — under joint position and velocity limits with its
``ConstrainedSolver`` (box ADMM, 30 iterations, one block per world, tile
Cholesky). One timed step is what ``solve_and_integrate(iterations=1,
use_graph=True)`` does: Jacobians and task residuals at the current state, the
box QP, the integration and forward kinematics of the new state, replayed as one
CUDA graph. It is weighted, not hierarchical, and not differentiable.

qpjax rows from :mod:`benchmarks.peers` in the same process: ``qpjax-1L`` (the
same weighted problem) and ``qpjax-2L`` (pose > posture, strict), each a
``jit(vmap(controller.solve))`` from ``qpos`` (kinematics included), float32.

    python -m benchmarks.mink_warp_peer [--batches 1 1024 16384 65536]

Needs ``warp-lang``, ``mujoco-warp`` (the version of mujoco, 3.17.0) and
``mink-warp`` importable; the GPU machine gets them as carried packages. Writes
``benchmarks/results/mink_warp_{gpu|cpu}.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")  # leave GPU memory for Warp

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import THROUGHPUT_COLUMNS, environment, markdown_table, save, time_python  # noqa: E402
from benchmarks.peers import panda_controller, qpjax_rows, random_states  # noqa: E402
from qpjax import models  # noqa: E402

DT = 0.01


def mink_warp_rows(batches, repeats=5, min_time=0.2, admm_iters=30):
    import mink_warp as mw
    import warp as wp

    wp.config.quiet = True
    wp.init()
    model = models.panda()
    vmax = np.asarray(model.numeric("velocity_limit").data)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)]
    device = "cuda:0" if wp.is_cuda_available() else "cpu"
    # mink-warp 0.1 tests ``model.jnt_type[j] in (mjJNT_HINGE, mjJNT_SLIDE)``; with mujoco
    # 3.17's enums a NumPy integer is never ``in`` that tuple, so every hinge is refused.
    # Compare as integers instead (the check's intent, unchanged).
    from mink_warp.limits import velocity_limit

    velocity_limit._SCALAR_JOINTS = tuple(int(j) for j in velocity_limit._SCALAR_JOINTS)
    rows = []
    for B in batches:
        q, pos, quat = random_states(model, B)
        t0 = time.perf_counter()
        cfg = mw.Configuration(model, q=q.astype(np.float32), nworld=B, device=device)
        frame = mw.FrameTask("tcp", "site", position_cost=1.0, orientation_cost=1.0)
        posture = mw.PostureTask(model, cost=0.1)
        frame.set_target(np.concatenate([quat, pos], axis=1).astype(np.float32), configuration=cfg)
        posture.set_target(model.key_qpos[0].astype(np.float32), configuration=cfg)
        limits = [mw.ConfigurationLimit(model), mw.VelocityLimit(model, dict(zip(names, vmax)))]
        solver = mw.ConstrainedSolver(cfg, limits=limits, admm_iters=admm_iters)
        step = lambda: solver.solve_and_integrate([frame, posture], DT, iterations=1, use_graph=True)  # noqa: E731
        step()
        wp.synchronize()
        first = time.perf_counter() - t0
        r = time_python(step, repeats=repeats, min_time=min_time, sync=wp.synchronize)
        v = solver.v.numpy()
        row = dict(
            system=f"mink-warp ConstrainedSolver (1 level, ADMM {admm_iters})",
            batch=B,
            compile_s=max(first - r, 0.0),
            run_s=r,
            solves_per_s=B / r,
            us_per_solve=r / B * 1e6,
            finite_fraction=float(np.isfinite(v).all(axis=1).mean()),
            device=device,
        )
        rows.append(row)
        print(row, flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", type=int, nargs="+", default=None)
    ap.add_argument("--skip-qpjax", action="store_true")
    args = ap.parse_args(argv)
    import jax

    gpu = jax.devices()[0].platform == "gpu"
    batches = args.batches or ([1, 1024, 16384, 65536] if gpu else [1, 64, 1024])
    rows = mink_warp_rows(batches)
    if not args.skip_qpjax:
        for levels in ("1L", "2L"):
            model, c = panda_controller(levels)
            rows += qpjax_rows(f"qpjax-{levels}", model, c, batches)
    env = environment()
    try:
        from importlib import metadata

        env["versions"].update({p: metadata.version(p) for p in ("warp-lang", "mujoco-warp", "mink-warp")})
    except Exception:  # noqa: BLE001  (versions are informative only)
        pass
    lines = [
        f"# mink-warp beside qpjax ({env['device']}, {env['date']})",
        "",
        "Panda, TCP pose + posture, joint position and velocity limits, float32, dt = 0.01 s.",
        "",
        *markdown_table(
            rows,
            THROUGHPUT_COLUMNS,
        ),
    ]
    save("mink_warp", {"environment": env, "results": rows}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
