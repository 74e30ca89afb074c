"""How far the twist layer's torques go past the actuators' ranges, float32.

The arm envs count a step as ``saturation`` when a torque lies beyond the
motor's ``ctrlrange`` by more than 1e-6 of the range (``qpjax.envs.common.saturated``:
MuJoCo clamps it). Through the layer the torque limits are hard constraints
of every level, so a torque past them is the QP's own feasibility error. Its
status counts a level solved up to ``status_tolerance`` (float32: 2e-3,
relative). This suite measures the excess against that tolerance.

Each of ``--envs`` arms runs ``--steps`` control steps of
``ArmReachTwist(robot=...)`` with uniformly random actions in ``[−1, 1]``
(twists that drive the torques to their limits at most steps). Every step
records the layer's torque and status. Reported per robot:

* the steps with a torque past the range by more than ``SATURATION_SLACK``
  (1e-6) of it (what the training runs count), and their statuses;
* the quantiles of the largest excess over a step's joints (as a fraction of
  the range) among those steps, and the joint it falls on;
* the share of steps where some torque is within 1e-3 of the range of a limit
  (where the torque rows are active).

    python -m benchmarks torque-excess [--robots panda arm3] [--envs 64] [--steps 120]

Writes ``benchmarks/results/torque_excess_<cpu|gpu>.{json,md}``.
"""

from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp
import numpy as np

import qpjax  # noqa: F401  (XLA flags before jax starts)
from benchmarks.common import environment, markdown_table, save
from qpjax import envs
from qpjax.envs.common import SATURATION_SLACK
from qpjax.solver.options import SolverOptions

QUANTILES = (0.5, 0.9, 0.99, 1.0)


def rollout(env, envs_n: int, steps: int, seed: int):
    """``(tau (T, B, n), status (T, B), low (n,), high (n,))`` of ``steps`` random actions."""
    reset = jax.jit(jax.vmap(env.reset))

    def one(state, action):
        tau, cmd = env.layer.command(state, action)
        return env.step(state, action), (tau, cmd.status)

    step = jax.jit(jax.vmap(one))
    k_reset, k_act = jax.random.split(jax.random.PRNGKey(seed))
    state = reset(jax.random.split(k_reset, envs_n))
    actions = jax.random.uniform(k_act, (steps, envs_n, env.action_size), jnp.float32, -1.0, 1.0)
    taus, statuses = [], []
    for t in range(steps):
        state, (tau, status) = step(state, actions[t])
        taus.append(np.asarray(tau))
        statuses.append(np.asarray(status))
    low, high = (np.asarray(a, np.float64) for a in env.task_env.torque_range)
    return np.stack(taus), np.stack(statuses), low, high


def excess_row(robot: str, tau, status, low, high) -> dict:
    """The row of one robot (module docstring); the excess in float64 whatever ``tau``'s dtype."""
    dtype = str(np.asarray(tau).dtype)
    tau = np.asarray(tau, np.float64)
    span = high - low
    excess = np.maximum(tau - high, low - tau) / span  # (T, B, n): > 0 beyond the range
    worst = excess.max(axis=-1)
    past = worst > SATURATION_SLACK
    row = {
        "robot": robot,
        "dtype": dtype,
        "steps": int(past.size),
        "past_steps": int(past.sum()),
        "past_share": float(past.mean()),
        "near_limit_share": float((np.abs(excess) < 1e-3).any(axis=-1).mean()),
        "statuses": {int(s): int((status == s).sum()) for s in np.unique(status)},
        "past_statuses": {int(s): int((status[past] == s).sum()) for s in np.unique(status[past])},
        "past_joint": np.bincount(excess.argmax(axis=-1)[past], minlength=tau.shape[-1]).tolist(),
    }
    for q in QUANTILES:
        row[f"q{q:g}"] = float(np.quantile(worst[past], q)) if past.any() else None
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="+", choices=["panda", "arm3"], default=["panda", "arm3"])
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    rows = []
    for robot in args.robots:
        env = envs.make_core("ArmReachTwist", robot=robot, episode_seconds=2.0)
        row = excess_row(robot, *rollout(env, args.envs, args.steps, args.seed))
        print(f"{robot}: {row['past_steps']} of {row['steps']} steps past a range, largest {row['q1']}")
        rows.append(row)
    env_info = environment()
    lines = [
        "# The twist layer's torques past the actuators' ranges (float32)",
        "",
        f"{env_info['device']}, {env_info['date']}; `python -m benchmarks torque-excess "
        f"{' '.join(argv if argv is not None else sys.argv[1:])}`. {args.envs} arms × {args.steps} control "
        "steps of uniformly random twist actions. A step is *past* where a torque exceeds its range by more "
        f"than {SATURATION_SLACK:g} of it (the training runs' `saturation`); the excess is the largest over "
        "the joints, as a fraction of the range. The solver's float32 `status_tolerance` is "
        f"{SolverOptions.DEFAULTS['status_tolerance'][1]:g}.",
        "",
    ]
    lines += markdown_table(
        rows,
        [
            ("robot", "robot", "s"),
            ("steps", "steps", "d"),
            ("past", "past_steps", "d"),
            ("share", "past_share", ".3f"),
            ("median excess", "q0.5", ".2g"),
            ("90 %", "q0.9", ".2g"),
            ("99 %", "q0.99", ".2g"),
            ("largest", "q1", ".2g"),
            ("a torque within 1e-3 of a limit", "near_limit_share", ".3f"),
        ],
    )
    lines += [
        "",
        "Statuses (0 solved, 1 partial, 2 none) of all steps and of the past ones, and the joint of the excess:",
        "",
    ]
    for r in rows:
        lines.append(f"* {r['robot']}: all {r['statuses']}, past {r['past_statuses']}, joint {r['past_joint']}")
    save("torque_excess", {"environment": env_info, "rows": rows}, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
