"""Kernel profile of the Panda velocity controllers: where a batched solve spends
its device time.

``jax.profiler`` traces ``calls`` calls of ``jit(vmap(controller.solve))`` (the
controllers of ``benchmarks/peers.py``, float32, 20 iterations a level) at one
batch size; the Perfetto trace it writes is summed per kernel name on the
device's streams: kernels per call, device time per call and per solve, and
the kernels that take most of it. On the CPU the "device" is XLA's CPU
thunks (the same summary, for a dry run).

    python -m benchmarks.profile_device --batch 16384 --levels 1L 2L [--backends ipm pallas]

Results: ``benchmarks/results/profile_<device>.{json,md}``.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import tempfile

import jax

from benchmarks.common import environment, markdown_table, save
from qpjax.scenarios import panda_controller, panda_inputs


def device_events(trace_dir: str):
    """``[(name, duration_us)]`` of the complete events on the device's streams."""
    paths = glob.glob(f"{trace_dir}/**/*.trace.json.gz", recursive=True) + glob.glob(
        f"{trace_dir}/**/perfetto_trace.json.gz", recursive=True
    )
    if not paths:
        raise RuntimeError(f"no trace written under {trace_dir}")
    with gzip.open(paths[0]) as f:
        trace = json.load(f)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    names = {
        e["pid"]: e["args"].get("name", "") for e in events if e.get("ph") == "M" and e.get("name") == "process_name"
    }
    gpu = {pid for pid, n in names.items() if "gpu" in n.lower() or "/device:" in n.lower()}
    pids = gpu or {pid for pid, n in names.items() if "cpu" in n.lower() or "host" in n.lower()}
    return [
        (e.get("name", "?"), float(e.get("dur", 0.0))) for e in events if e.get("ph") == "X" and e.get("pid") in pids
    ]


def profile(levels: str, batch: int, calls: int, backend: str = "ipm"):
    _, c = panda_controller(levels, backend=backend)
    params, data = panda_inputs(c, batch)
    solve = jax.jit(jax.vmap(c.solve))
    jax.block_until_ready(solve(params, data))  # compile outside the trace
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d, create_perfetto_trace=True):
            for _ in range(calls):
                jax.block_until_ready(solve(params, data))
        events = device_events(d)
    per_name = collections.defaultdict(lambda: [0, 0.0])
    for name, dur in events:
        per_name[name][0] += 1
        per_name[name][1] += dur
    total = sum(v[1] for v in per_name.values())
    top = sorted(per_name.items(), key=lambda kv: -kv[1][1])[:25]
    row = {
        "controller": levels if backend == "ipm" else f"{levels} ({backend})",
        "batch": batch,
        "calls": calls,
        "kernels_per_call": len(events) / calls,
        "distinct_kernels": len(per_name),
        "device_us_per_call": total / calls,
        "device_ns_per_solve": 1e3 * total / calls / batch,
        "top": [
            {
                "name": n[:120],
                "count_per_call": v[0] / calls,
                "us_per_call": v[1] / calls,
                "share": v[1] / total if total else 0.0,
            }
            for n, v in top
        ],
    }
    print({k: v for k, v in row.items() if k != "top"}, flush=True)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=16384)
    ap.add_argument("--levels", nargs="+", default=["1L", "2L"])
    ap.add_argument("--calls", type=int, default=5)
    ap.add_argument("--backends", nargs="+", default=["ipm"], help="level solvers: ipm (XLA), pallas (the kernel)")
    args = ap.parse_args(argv)
    env = environment()
    rows = []
    lines = [
        "# Kernel profile",
        "",
        f"{env['device']}, {env['date']}; `benchmarks/profile_device.py`, "
        f"batch {args.batch}, float32, 20 IPM iterations a level, {args.calls} calls traced.",
        "",
    ]
    for levels in args.levels:
        for backend in args.backends:
            rows.append(profile(levels, args.batch, args.calls, backend))
        save("profile", {"environment": env, "rows": rows}, "\n".join(lines) + "\n", quiet=True)
    lines += markdown_table(
        rows,
        [
            ("controller", "controller", "s"),
            ("batch", "batch", "d"),
            ("kernels per call", "kernels_per_call", ".0f"),
            ("distinct kernels", "distinct_kernels", "d"),
            ("device µs per call", "device_us_per_call", ".1f"),
            ("device ns per solve", "device_ns_per_solve", ".1f"),
        ],
    )
    for r in rows:
        lines += ["", f"## {r['controller']}: the kernels with most device time", ""]
        lines += markdown_table(
            r["top"],
            [
                ("kernel", "name", "s"),
                ("per call", "count_per_call", ".1f"),
                ("µs per call", "us_per_call", ".1f"),
                ("share", "share", ".3f"),
            ],
        )
    save("profile", {"environment": env, "rows": rows}, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
