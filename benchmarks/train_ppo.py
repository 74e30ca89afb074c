"""PPO (brax's trainer) on the qpjax envs, with the QP action layer and with raw
actions, same budget and seed: learning curves, steps and wall time to 90 %
success, final success rate.

    python benchmarks/train_ppo.py --env arm --action both --config small   # CPU, minutes
    python benchmarks/train_ppo.py --env auv --action both --config full    # GPU

``--action task``: ``qpjax/ArmReachTwist-v0`` (TCP twist through the 2-level QP)
or ``qpjax/AUVStationKeepingWrench-v0`` (surge/sway/heave/yaw wrench over a
level that keeps the vehicle level); ``--action twist`` (AUV only): the body
twist variant ``qpjax/AUVStationKeepingTwist-v0``; ``--action raw``: joint
torques / thrusts. Success is measured by brax's
evaluator with the policy's mean action (``deterministic_eval``):
``eval/episode_success`` is the fraction of eval episodes that end within tolerance (the env's ``metrics["success"]`` is 1 only at a successful last
step). Writes ``benchmarks/results/ppo_{env}_{config}_{cpu|gpu}.json`` and ``.png``.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import envs  # noqa: E402  (MUJOCO_GL and XLA flags before jax starts)
import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import environment  # noqa: E402
from envs.brax_training import wrap_for_brax_training  # noqa: E402

ENVS = {("arm", "task"): "ArmReachTwist", ("arm", "raw"): "ArmReach",
        ("auv", "task"): "AUVStationKeepingWrench", ("auv", "twist"): "AUVStationKeepingTwist",
        ("auv", "raw"): "AUVStationKeeping"}

# PPO settings: "tiny" for the test, "small" for a CPU (minutes), "full" for one GPU
CONFIGS = {
    "tiny": dict(num_timesteps=512, num_envs=8, batch_size=8, num_minibatches=2, unroll_length=8,
                 num_updates_per_batch=1, num_evals=1, num_eval_envs=8),  # one eval, after training
    "small": dict(num_timesteps=300_000, num_envs=64, batch_size=64, num_minibatches=4, unroll_length=10,
                  num_updates_per_batch=4, num_evals=11, num_eval_envs=64),
    "full": dict(num_timesteps=10_000_000, num_envs=2048, batch_size=512, num_minibatches=8, unroll_length=10,
                 num_updates_per_batch=4, num_evals=21, num_eval_envs=512),
}
# episode lengths (s): long enough to reach the farthest target at the action layer's speed limits
EPISODE_SECONDS = {"tiny": {"arm": 0.2, "auv": 0.2}, "small": {"arm": 2.0, "auv": 5.0},
                   "full": {"arm": 2.0, "auv": 5.0}}


def train(env_key: str, action: str, config: str, seed: int = 0, progress=True, timesteps=None, on_eval=None):
    """Train one PPO policy; returns its record (curve, time to 90 %, final success).

    ``timesteps`` overrides the config's budget; ``on_eval(record)`` is called
    after every evaluation with the record so far (to save partial curves)."""
    from brax.training.agents.ppo import train as ppo
    cfg = dict(CONFIGS[config])
    if timesteps is not None:
        cfg["num_timesteps"] = int(timesteps)
    episode_seconds = EPISODE_SECONDS[config][env_key]
    env = envs.make_core(ENVS[(env_key, action)], episode_seconds=episode_seconds)
    base = env.env if isinstance(env, envs.TaskSpaceEnv) else env
    curve = []
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=cfg["num_timesteps"], desc=f"{ENVS[(env_key, action)]}", unit="step", leave=True)

    def progress_fn(step, metrics):
        curve.append({"step": int(step), "wall_s": time.perf_counter() - t0,
                      "success": float(metrics["eval/episode_success"]),
                      "reward": float(metrics["eval/episode_reward"]),
                      "position_error": float(metrics["eval/episode_position_error"]) / base.episode_steps})
        if bar is not None:
            bar.update(int(step) - bar.n)
            bar.set_postfix(success=f"{curve[-1]['success']:.2f}")
        if on_eval is not None:
            on_eval(record(finished=False))

    def record(finished=True):
        reached = [c for c in curve if c["success"] >= 0.9]
        return {"env": ENVS[(env_key, action)], "action": action, "config": config, "seed": seed,
                "ppo": cfg, "episode_seconds": episode_seconds, "curve": list(curve),
                "steps_to_90": reached[0]["step"] if reached else None,
                "wall_s_to_90": reached[0]["wall_s"] if reached else None,
                "final_success": curve[-1]["success"] if curve else None,
                "wall_s": time.perf_counter() - t0, "finished": finished}

    _, _, metrics = ppo.train(
        environment=env, episode_length=base.episode_steps, wrap_env_fn=wrap_for_brax_training,
        learning_rate=3e-4, entropy_cost=1e-3, discounting=0.97, reward_scaling=0.1,
        normalize_observations=True, action_repeat=1, deterministic_eval=True, seed=seed,
        progress_fn=progress_fn, **cfg)
    if bar is not None:
        bar.close()
    return record()


def plot(records, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    for r in records:
        ax.plot([c["step"] for c in r["curve"]], [c["success"] for c in r["curve"]], marker="o", ms=3,
                label=f"{r['action']} ({r['env']})")
    ax.axhline(0.9, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("env steps")
    ax.set_ylabel("eval success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", choices=["arm", "auv"], default="arm")
    ap.add_argument("--action", choices=["task", "twist", "raw", "both"], default="both")
    ap.add_argument("--config", choices=sorted(CONFIGS), default="small")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timesteps", type=int, default=None, help="override the config's env-step budget")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    args = ap.parse_args(argv)
    actions = ["task", "raw"] if args.action == "both" else [args.action]
    env_info = environment()
    kind = "gpu" if jax.devices()[0].platform == "gpu" else "cpu"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"ppo_{args.env}_{args.config}_{kind}"
    records = []

    def write(partial=None):  # after every evaluation: a run stopped at a time limit keeps its curve
        runs = records + ([partial] if partial is not None else [])
        (out / f"{stem}.json").write_text(json.dumps({"environment": env_info, "runs": runs}, indent=1))
        plot(runs, out / f"{stem}.png", f"PPO (brax), {args.env}, {args.config} config, {env_info['device']}")

    for a in actions:
        records.append(train(args.env, a, args.config, args.seed, timesteps=args.timesteps, on_eval=write))
        write()
    for r in records:
        s90 = "not reached" if r["steps_to_90"] is None else f"{r['steps_to_90']:,} steps / {r['wall_s_to_90']:.0f} s"
        print(f"{r['env']:>24} ({r['action']}): final success {r['final_success']:.2f}, 90 %: {s90}, "
              f"total {r['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
