"""Merge training results written apart (one process per seed, each its own
``--out``) into one result file: its runs, the summary over them and the plot.

    python -m benchmarks.merge_runs OUT.json IN.json [IN.json ...] [--title "..."]

A (label, seed) in several inputs is taken from the last. A new ``OUT.json``'s
``environment`` is the first input's, with ``processes``: how many files (each
one process) the runs came from. Where ``OUT.json`` exists, its environment
stays and its runs are kept unless an input has the same (label, seed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from benchmarks.learning_curves import summarize
from benchmarks.train_ppo import plot
from qpjax.errors import ConfigurationError


def merge(paths: list[Path], into: Path | None = None) -> dict:
    """The result of the runs of ``paths`` (and of ``into`` where it exists)."""
    if not paths:
        raise ConfigurationError("merge_runs: give at least one input result file")
    records = [json.loads(Path(p).read_text()) for p in paths]
    runs: dict = {}
    base = json.loads(into.read_text()) if into is not None and into.exists() else None
    for rec in ([base] if base else []) + records:
        for r in rec["runs"]:
            runs[(r["label"], r["seed"])] = r
    merged = sorted(runs.values(), key=lambda r: (r["label"], r["seed"]))
    env = base["environment"] if base else dict(records[0]["environment"], processes=len(records))
    return {"environment": env, "summary": summarize(merged), "runs": merged}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", type=Path)
    ap.add_argument("inputs", type=Path, nargs="+")
    ap.add_argument("--title", default=None, help="the plot's title (default: the output's stem)")
    args = ap.parse_args(argv)
    missing = [str(p) for p in args.inputs if not p.exists()]
    if missing:
        raise ConfigurationError(f"merge_runs: no such input file: {', '.join(missing)}")
    result = merge(args.inputs, args.out)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    plot(result["runs"], args.out.with_suffix(".png"), args.title or args.out.stem)
    print(f"{len(result['runs'])} runs from {len(args.inputs)} files: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
