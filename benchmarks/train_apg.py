"""Analytic policy gradient through MJX and the QP action layer (:mod:`qpjax.envs.apg`),
several seeds, written like :mod:`benchmarks.train_ppo` so that the two are
compared on one scale (eval success vs env steps and wall time):

    python -m benchmarks.train_apg --variant auv-twist-fast-10hz --seeds 0 1 2   # CPU

Writes ``apg_<name>_<cpu|gpu>.json`` / ``.png`` in ``--out`` after every evaluation.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from benchmarks.common import add_out_argument, environment
from benchmarks.learning_curves import read_off, summarize
from benchmarks.train_ppo import EPISODE_SECONDS, VARIANTS, plot, print_summary
from qpjax.envs import apg, training


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variant", choices=sorted(VARIANTS), default="auv-twist-fast-10hz")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--horizon", type=int, default=20, help="control steps per gradient window")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--learning-rate", type=float, default=1e-3)
    ap.add_argument("--name", default=None, help="result file stem (default: the variant's env)")
    add_out_argument(ap)
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    env_name, kwargs, *_ = VARIANTS[args.variant]
    kwargs = dict(kwargs, episode_seconds=EPISODE_SECONDS["small"][args.variant.split("-")[0]])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"apg_{args.name or args.variant.split('-')[0]}_{training.device_kind()}"
    env_info = environment()
    records = []

    def write(partial=None):
        runs = records + ([partial] if partial is not None else [])
        (out / f"{stem}.json").write_text(
            json.dumps({"environment": env_info, "summary": summarize(runs), "runs": runs}, indent=1)
        )
        plot(runs, out / f"{stem}.png", f"APG through the QP layer, {env_info['device']}")

    for seed in args.seeds:
        record = apg.train(
            env_name,
            seed,
            env_kwargs=kwargs,
            num_envs=args.num_envs,
            horizon=args.horizon,
            iterations=args.iterations,
            learning_rate=args.learning_rate,
            label=f"apg-{args.variant}",
            on_eval=lambda partial: write(read_off(partial)),
        )
        records.append(read_off(record))
        write()
    print_summary(records)
    return 0


if __name__ == "__main__":
    sys.exit(main())
