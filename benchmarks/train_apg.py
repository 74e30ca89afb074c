"""First-order training through MJX and the QP action layer: analytic policy
gradient (:mod:`qpjax.envs.apg`) or short-horizon actor–critic
(:mod:`qpjax.envs.shac`), several seeds, written like :mod:`benchmarks.train_ppo`
so that they and PPO are compared on one scale (eval success vs env steps and
wall time, the training episodes' hard-limit violations):

    python -m benchmarks.train_apg --variant auv-twist-fast-10hz --seeds 0 1 2                 # APG, CPU
    python -m benchmarks.train_apg --trainer shac --variant auv-twist-fast-10hz --seeds 0 1 2  # SHAC, CPU

Writes ``<trainer>_<name>_<cpu|gpu>.json`` / ``.png`` in ``--out`` after every
evaluation; runs of other labels or seeds already in the file are kept.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from benchmarks.common import add_out_argument, environment
from benchmarks.learning_curves import read_off, summarize
from benchmarks.train_ppo import EPISODE_SECONDS, VARIANTS, plot, print_summary
from qpjax.envs import apg, shac, training


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trainer", choices=["apg", "shac"], default="apg")
    ap.add_argument("--variant", choices=sorted(VARIANTS), default="auv-twist-fast-10hz")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--horizon", type=int, default=20, help="control steps per gradient window")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--learning-rate", type=float, default=None, help="(the actor's; default: the trainer's)")
    ap.add_argument(
        "--learning-rate-decay",
        choices=["constant", "linear"],
        default="constant",
        help="SHAC: both learning rates constant, or falling linearly to zero over the iterations",
    )
    ap.add_argument(
        "--action-noise",
        type=float,
        default=0.0,
        help="SHAC: σ of the Gaussian added to the actor's output before tanh in the training windows",
    )
    ap.add_argument("--num-evals", type=int, default=11)
    ap.add_argument("--episode-seconds", type=float, default=None, help="default: the variant's small config")
    ap.add_argument(
        "--tag", default="", help="appended to the run label after a '-' (a setting under study: --tag 8envs)"
    )
    ap.add_argument("--name", default=None, help="result file stem (default: the variant's env)")
    add_out_argument(ap)
    return ap


def run_label(trainer: str, variant: str, tag: str = "") -> str:
    """``<trainer>-<variant>[-<tag>]``; ``--tag=-8envs`` (the older spelling) gives the label of ``--tag 8envs``."""
    tag = tag.lstrip("-")
    return f"{trainer}-{variant}" + (f"-{tag}" if tag else "")


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    env_name, kwargs, *_ = VARIANTS[args.variant]
    seconds = args.episode_seconds or EPISODE_SECONDS["small"][args.variant.split("-")[0]]
    kwargs = dict(kwargs, episode_seconds=seconds)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{args.trainer}_{args.name or args.variant.split('-')[0]}_{training.device_kind()}"
    path = out / f"{stem}.json"
    label = run_label(args.trainer, args.variant, args.tag)
    keep = [r for r in json.loads(path.read_text())["runs"]] if path.exists() else []
    env_info = environment()
    records = []

    def write(partial=None):
        mine = {(r["label"], r["seed"]) for r in records + ([partial] if partial else [])}
        runs = [r for r in keep if (r["label"], r["seed"]) not in mine] + records + ([partial] if partial else [])
        path.write_text(json.dumps({"environment": env_info, "summary": summarize(runs), "runs": runs}, indent=1))
        plot(runs, out / f"{stem}.png", f"{args.trainer.upper()} through the QP layer, {env_info['device']}")

    common = dict(
        env_kwargs=kwargs,
        num_envs=args.num_envs,
        horizon=args.horizon,
        iterations=args.iterations,
        num_evals=args.num_evals,
        label=label,
        on_eval=lambda partial: write(read_off(partial)),
    )
    for seed in args.seeds:
        if args.trainer == "apg":
            lr = {} if args.learning_rate is None else {"learning_rate": args.learning_rate}
            record = apg.train(env_name, seed, **common, **lr)
        else:
            lr = {} if args.learning_rate is None else {"actor_learning_rate": args.learning_rate}
            record = shac.train(
                env_name,
                seed,
                **common,
                **lr,
                learning_rate_decay=args.learning_rate_decay,
                action_noise=args.action_noise,
            )
        records.append(read_off(record))
        write()
    print_summary(records)
    print(f"results: {path}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
