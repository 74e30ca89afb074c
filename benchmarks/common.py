"""Timing and reporting helpers shared by the benchmarks.

Every result records the device and package versions; run times are medians
over repeats after a warm-up call, with ``block_until_ready``; compile time is
measured apart (first call minus a run)."""

import json
import platform
import statistics
import time
from importlib import metadata
from pathlib import Path

import jax

import qpjax  # noqa: F401  (XLA flags before jax starts)

# compile times are measured cold: no program from qpjax's persistent cache
jax.config.update("jax_enable_compilation_cache", False)

RESULTS = Path(__file__).resolve().parent / "results"
# where the training runners write unless told ``--out benchmarks/results`` (to publish):
# outside the committed results, so that a first try cannot rewrite them
RUNS = Path(__import__("os").environ.get("QPJAX_RUNS", Path.home() / ".cache" / "qpjax" / "runs"))


def add_out_argument(ap) -> None:
    """``--out``: the results folder, :data:`RUNS` unless told ``benchmarks/results``."""
    ap.add_argument(
        "--out",
        default=str(RUNS),
        help=f"results folder (default {RUNS}, or $QPJAX_RUNS; --out benchmarks/results to publish)",
    )


def environment() -> dict:
    dev = jax.devices()[0]
    versions = {}
    for pkg in (
        "jax",
        "jaxlib",
        "qpax",
        "mujoco",
        "mujoco-mjx",
        "numpy",
        "daqp",
        "quadprog",
        "clarabel",
        "mink",
        "brax",
        "gymnasium",
        "optax",
    ):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return {
        "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": __import__("os").cpu_count(),
        "x64": bool(jax.config.jax_enable_x64),
        "versions": versions,
        "date": time.strftime("%Y-%m-%d %H:%M"),
    }


def time_jax(fn, *args, repeats: int = 7, min_time: float = 0.2):
    """(compile_s, run_s): compile = first call − one run; run = median of repeats,
    each repeat looping enough calls to last ``min_time``."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    one = time.perf_counter() - t0
    loops = max(1, int(min_time / max(one, 1e-9)))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(loops):
            out = fn(*args)
        jax.block_until_ready(out)
        runs.append((time.perf_counter() - t0) / loops)
    run = statistics.median(runs)
    return max(first - run, 0.0), run


def throughput_row(system: str, fn, *args, batch: int, repeats: int = 5, **extra) -> dict:
    """One table row for a batched ``fn(*args)`` of ``batch`` problems: compile and run
    seconds (:func:`time_jax`), solves/s, µs per solve, and the status fractions
    (``solved_fraction``: ``SOLUTION_FOUND``, ``partial_fraction``: ``PARTIAL_SOLUTION_FOUND``)
    when ``fn`` returns something with a ``status``; ``extra`` is added to the row."""
    import numpy as np

    from qpjax import Status

    compile_s, run_s = time_jax(fn, *args, repeats=repeats)
    row = dict(system=system, batch=batch, compile_s=compile_s, run_s=run_s, solves_per_s=batch / run_s)
    row["us_per_solve"] = run_s / batch * 1e6
    status = getattr(fn(*args), "status", None)
    if status is not None:
        status = np.asarray(status)
        row["solved_fraction"] = float(np.mean(status == Status.SOLUTION_FOUND))
        row["partial_fraction"] = float(np.mean(status == Status.PARTIAL_SOLUTION_FOUND))
    row.update(extra)
    print(row, flush=True)
    return row


def time_python(fn, repeats: int = 5, min_time: float = 0.2, sync=None):
    """Median seconds per call of ``fn()`` (Python loops, CPU peers; or launches on a
    device, with ``sync()`` waiting for the device at the end of each repeat)."""
    sync = sync or (lambda: None)
    fn()
    sync()
    t0 = time.perf_counter()
    fn()
    sync()
    one = time.perf_counter() - t0
    loops = max(1, int(min_time / max(one, 1e-9)))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(loops):
            fn()
        sync()
        runs.append((time.perf_counter() - t0) / loops)
    return statistics.median(runs)


# the columns of a throughput table (:func:`throughput_row`'s keys), for :func:`markdown_table`
THROUGHPUT_COLUMNS = [
    ("system", "system", "s"),
    ("batch", "batch", "d"),
    ("solves/s", "solves_per_s", ".3g"),
    ("µs/solve", "us_per_solve", ".3g"),
    ("compile s", "compile_s", ".1f"),
]


def markdown_table(rows, columns) -> list[str]:
    """Markdown lines of ``rows`` (dicts); ``columns``: (header, key, format) triples,
    a missing key printed as "–"."""
    lines = ["| " + " | ".join(c[0] for c in columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        cells = [format(r[k], f) if r.get(k) is not None else "–" for _, k, f in columns]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


# the status columns of a closed-loop table (rows with ``ticks_solved``), for :func:`status_lines`
STATUS_COLUMNS = [
    ("solved", "ticks_solved", ".4f"),
    ("partial", "ticks_partial", ".4f"),
    ("none", "ticks_none", ".4f"),
]


def status_lines(rows, columns=()) -> list[str]:
    """Markdown lines "qpjax statuses over all ticks" of the rows that carry
    ``ticks_solved`` (none: no lines); ``columns`` are appended to
    :data:`STATUS_COLUMNS`."""
    q_rows = [r for r in rows if "ticks_solved" in r]
    if not q_rows:
        return []
    return ["", "qpjax statuses over all ticks:", ""] + markdown_table(
        q_rows, [("system", "system", "s"), *STATUS_COLUMNS, *columns]
    )


def save(name: str, payload: dict, table: str, quiet: bool = False):
    RESULTS.mkdir(parents=True, exist_ok=True)
    tag = payload["environment"]["device"].split(":")[0]
    (RESULTS / f"{name}_{tag}.json").write_text(json.dumps(payload, indent=2))
    (RESULTS / f"{name}_{tag}.md").write_text(table)
    if not quiet:
        print(table)
