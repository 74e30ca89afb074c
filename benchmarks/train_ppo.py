"""PPO (brax's trainer) on the qpjax envs, through the QP action layer and with raw
actions, same budget, same seeds: learning curves (success vs env steps and vs
wall time, mean and spread over seeds), env steps and wall time to 90 % success.

    python -m benchmarks.train_ppo --variants auv-raw auv-twist --seeds 0 1 2 --config small   # CPU
    python -m benchmarks.train_ppo --variants arm3-raw arm3-twist --seeds 0 1 2 --name arm3    # CPU
    python -m benchmarks.train_ppo --variants arm-raw arm-twist --seeds 0 1 2 --config full    # GPU

A variant is an env (a registered core) with its env and action-layer keyword
arguments (:data:`VARIANTS`); ``--name`` names the result files
(``ppo_<name>_<config>_<cpu|gpu>.json`` / ``.png`` in ``--out``), written after
every evaluation so that a run stopped at a time limit keeps its curve.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from benchmarks.common import add_out_argument, environment
from benchmarks.learning_curves import read_off, summarize
from qpjax.envs import training

# name -> (registered core, keyword arguments of envs.make_core[, PPO overrides])
VARIANTS = {
    "auv-raw": ("AUVStationKeeping", {}),
    "auv-wrench": ("AUVStationKeepingWrench", {}),
    "auv-twist": ("AUVStationKeepingTwist", {}),
    # the twist tracked with a 0.1 s time constant (default 0.5 s)
    "auv-twist-fast": ("AUVStationKeepingTwist", {"layer_kwargs": {"time_constant": 0.1}}),
    # a larger twist per unit action (1.5 m/s, 1.5 rad/s; default 0.5)
    "auv-twist-wide": ("AUVStationKeepingTwist", {"layer_kwargs": {"max_linear": 1.5, "max_angular": 1.5}}),
    # 10 Hz control (each action held 0.1 s; default 50 Hz)
    "auv-twist-fast-10hz": ("AUVStationKeepingTwist", {"control_dt": 0.1, "layer_kwargs": {"time_constant": 0.1}}),
    "auv-raw-10hz": ("AUVStationKeeping", {"control_dt": 0.1}),
    # the tracking time constant of auv-twist-fast and PPO's learning rate 1e-3 (default 3e-4)
    "auv-twist-fast-lr": ("AUVStationKeepingTwist", {"layer_kwargs": {"time_constant": 0.1}}, {"learning_rate": 1e-3}),
    "auv-raw-lr": ("AUVStationKeeping", {}, {"learning_rate": 1e-3}),
    "arm-raw": ("ArmReach", {}),
    "arm-twist": ("ArmReachTwist", {}),
    # ... with the near-target reward bonus (ArmReach's precision_bonus; arm3's best reward)
    "arm-raw-bonus": ("ArmReach", {"precision_bonus": 1.0}),
    "arm-twist-bonus": ("ArmReachTwist", {"precision_bonus": 1.0}),
    # the 3-joint arm reaching positions: the CPU-sized arm comparison
    "arm3-raw": ("ArmReach", {"robot": "arm3"}),
    "arm3-twist": ("ArmReachTwist", {"robot": "arm3"}),
    # ... at 20 Hz (each action held 50 ms; default 100 Hz)
    "arm3-raw-20hz": ("ArmReach", {"robot": "arm3", "control_dt": 0.05}),
    "arm3-twist-20hz": ("ArmReachTwist", {"robot": "arm3", "control_dt": 0.05}),
    # ... with the near-target reward bonus (ArmReach's precision_bonus)
    "arm3-raw-bonus": ("ArmReach", {"robot": "arm3", "precision_bonus": 1.0}),
    "arm3-twist-bonus": ("ArmReachTwist", {"robot": "arm3", "precision_bonus": 1.0}),
    # the 3-joint arm among obstacles (arm3_scene): contacts counted; the layer adds collision avoidance
    "scene-raw": ("ArmReach", {"robot": "arm3_scene"}),
    "scene-twist": ("ArmReachTwist", {"robot": "arm3_scene"}),
    # reverse mode through the physics (no MJX constraint solver): for benchmarks.train_apg
    "arm-twist-diff": ("ArmReachTwist", {"differentiable": True}),
    "arm-twist-diff-bonus": ("ArmReachTwist", {"differentiable": True, "precision_bonus": 1.0}),
    "arm3-twist-diff": ("ArmReachTwist", {"robot": "arm3", "differentiable": True}),
    # ... with the precision bonus (PPO's best arm3 reward, arm3-twist-bonus)
    "arm3-twist-diff-bonus": ("ArmReachTwist", {"robot": "arm3", "differentiable": True, "precision_bonus": 1.0}),
}
# episode lengths (s): long enough to reach the farthest target at the action layer's speed limits
EPISODE_SECONDS = {
    "tiny": {"arm": 0.2, "arm3": 0.2, "scene": 0.2, "auv": 0.2},
    "small": {"arm": 2.0, "arm3": 2.0, "scene": 2.0, "auv": 5.0},
    "small-sgd": {"arm": 2.0, "arm3": 2.0, "scene": 2.0, "auv": 5.0},
    "full": {"arm": 2.0, "arm3": 2.0, "scene": 2.0, "auv": 5.0},
}


def variant_kwargs(name: str, config: str) -> tuple[str, dict, dict]:
    """``(registered core, env keyword arguments, PPO overrides)`` of a variant."""
    env_name, kwargs, *ppo = VARIANTS[name]
    return env_name, dict(kwargs, episode_seconds=EPISODE_SECONDS[config][name.split("-")[0]]), (ppo or [{}])[0]


def _count(v) -> str:
    return "not reached" if v is None else f"{v:,.0f}"


def print_summary(runs: list[dict]) -> None:
    """One line per variant: final success (mean [min, max]) and env steps to 90 %."""
    for label, s in summarize(runs).items():
        print(
            f"{label:>16}: final success {s['final_success_mean']:.2f} [{s['final_success_min']:.2f}, "
            f"{s['final_success_max']:.2f}], steps to 90 % {_count(s['steps_to_90_mean'])} "
            f"({s['not_reached']} of {len(s['seeds'])} seeds not reached), held from "
            f"{_count(s['steps_to_90_held_mean'])} ({s['not_held']} not held)"
        )
        if "violations" in s:
            v = s["violations"]
            counts = ", ".join(
                f"{k} {c['steps']:,} steps / {c['episodes']:,} episodes"
                for k, c in v.items()
                if k not in ("episodes", "steps")
            )
            print(f"{'':>16}  training violations over {v['episodes']:,} episodes: {counts}")


def plot(runs: list[dict], path: Path, title: str) -> None:
    """Success vs env steps and vs wall time: one line per variant (mean over seeds on the
    common evaluation steps), the band from the worst to the best seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for i, label in enumerate(dict.fromkeys(r["label"] for r in runs)):
        rs = [r for r in runs if r["label"] == label and r["curve"]]
        if not rs:
            continue
        n = min(len(r["curve"]) for r in rs)
        for ax, key in zip(axes, ("step", "wall_s")):
            x = np.mean([[c[key] for c in r["curve"][:n]] for r in rs], axis=0)
            y = np.array([[c["success"] for c in r["curve"][:n]] for r in rs])
            ax.plot(x, y.mean(0), marker="o", ms=3, color=f"C{i}", label=f"{label} ({len(rs)} seeds)")
            ax.fill_between(x, y.min(0), y.max(0), color=f"C{i}", alpha=0.2)
    for ax, xlabel in zip(axes, ("env steps", "wall time (s, compile included)")):
        ax.axhline(0.9, color="grey", lw=0.8, ls="--")
        ax.set_xlabel(xlabel)
        ax.set_ylim(-0.02, 1.02)
    axes[0].set_ylabel("eval success rate")
    axes[0].legend(fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", nargs="+", choices=sorted(VARIANTS), default=["auv-raw", "auv-twist"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--config", choices=sorted(training.CONFIGS), default="small")
    ap.add_argument("--timesteps", type=int, default=None, help="override the config's env-step budget")
    ap.add_argument("--name", default=None, help="result file stem (default: the first variant's env)")
    add_out_argument(ap)
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    env_info = environment()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = args.name or args.variants[0].split("-")[0]
    stem = f"ppo_{name}_{args.config}_{training.device_kind()}"
    path = out / f"{stem}.json"
    # runs of other variants or seeds already in the file are kept (one file grows over several calls)
    keep = json.loads(path.read_text())["runs"] if path.exists() else []
    done = {(r["label"], r["seed"]) for r in keep if r["finished"]}
    records = []

    def write(partial=None):
        runs = [r for r in keep if (r["label"], r["seed"]) not in {(q["label"], q["seed"]) for q in records}]
        runs = runs + records + ([partial] if partial is not None else [])
        summary = summarize(runs)
        path.write_text(json.dumps({"environment": env_info, "summary": summary, "runs": runs}, indent=1))
        plot(runs, out / f"{stem}.png", f"PPO (brax), {args.config} config, {env_info['device']}")

    for seed in args.seeds:
        for v in args.variants:
            if (v, seed) in done:
                print(f"{v} seed {seed}: already recorded in {path}, skipped", flush=True)
                continue
            env_name, kwargs, ppo_kwargs = variant_kwargs(v, args.config)
            record = training.train(
                env_name,
                args.config,
                seed,
                env_kwargs=kwargs,
                timesteps=args.timesteps,
                ppo_kwargs=ppo_kwargs,
                label=v,
                on_eval=lambda partial: write(read_off(partial)),
            )
            records.append(read_off(record))
            write()
    write()  # the summary and the plot also of runs done in earlier calls
    print_summary(records)
    print(f"results: {path}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
