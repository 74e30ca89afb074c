"""Differentiable tuning: optimise a controller's gains and weights with optax by
backpropagating through an MJX rollout of the controlled arm.

The TCP follows a circle (radius 5 cm, one turn in ``--seconds``) under a
2-level controller: level 0 the TCP position (``BodyPositionTask``: gain ``k``
and a feed-forward ``α · ṗ*``, the target-shaping parameter), level 1 a
posture (weight ``w``, gain ``k_q``); hard joint position, velocity and torque
limits. The torque command (bias included) drives MJX for the whole rollout;
the cost is the mean squared tracking error plus a small torque cost::

    J(θ) = mean_t ‖p*(t) − p(t)‖² / (1 cm)² + 1e-4 · mean_t ‖τ(t) / τ_max‖²,
    θ = (log k, log w, log k_q, α)

``jax.grad`` of ``J`` goes through every QP of the hierarchy at every control
step and through the physics; Adam follows it.

    python examples/tune_gains.py [--model panda] [--steps 40] [--seconds 1.0]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

import qpjax  # noqa: F401  (XLA flags before jax starts)
from qpjax.envs.tuning import SITES, Setup, initial_theta, rollout_cost


def main(argv=None):
    import optax

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default="panda", choices=sorted(SITES))
    ap.add_argument("--steps", type=int, default=40, help="Adam steps")
    ap.add_argument("--seconds", type=float, default=1.0, help="rollout length (one turn of the circle)")
    ap.add_argument("--lr", type=float, default=0.1)
    ap.add_argument("--out", default="tune_gains_out", help="directory for the JSON and PNG (created)")
    args = ap.parse_args(argv)
    setup = Setup(args.model, args.seconds)
    value_and_grad = jax.jit(jax.value_and_grad(lambda th: rollout_cost(th, setup)))
    opt = optax.adam(args.lr)
    theta = initial_theta()
    state = opt.init(theta)
    print("compiling the rollout's gradient (minutes on a CPU)...", flush=True)
    t0 = time.perf_counter()
    cost, g = jax.block_until_ready(value_and_grad(theta))
    print(f"compile + first step {time.perf_counter() - t0:.1f} s on {jax.devices()[0].platform}")
    history = []
    from tqdm import tqdm

    for it in tqdm(range(args.steps), desc="tuning"):
        cost, g = value_and_grad(theta)
        history.append({"step": it, "cost": float(cost), "theta": np.asarray(theta).tolist()})
        updates, state = opt.update(g, state)
        theta = optax.apply_updates(theta, updates)
    final = float(value_and_grad(theta)[0])
    wall = time.perf_counter() - t0
    k, w, kq, alpha = np.asarray(theta)
    print(
        f"cost {history[0]['cost']:.3f} -> {final:.3f} ({final / history[0]['cost']:.1%}); "
        f"k = {np.exp(k):.1f} 1/s, w = {np.exp(w):.3f}, k_q = {np.exp(kq):.2f} 1/s, α = {alpha:.2f}"
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    record = {
        "model": args.model,
        "device": jax.devices()[0].device_kind,
        "rollout_steps": setup.steps,
        "adam_steps": args.steps,
        "initial_cost": history[0]["cost"],
        "final_cost": final,
        "theta_final": np.asarray(theta).tolist(),
        "wall_s": wall,
        "history": history,
    }
    (out / f"tune_gains_{args.model}.json").write_text(json.dumps(record, indent=1))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.semilogy([h["cost"] for h in history] + [final])
        ax.set_xlabel("Adam step")
        ax.set_ylabel("tracking cost J")
        ax.set_title(f"gradient through {setup.steps} QP hierarchies + MJX ({args.model})")
        fig.tight_layout()
        fig.savefig(out / f"tune_gains_{args.model}.png", dpi=120)
    except ImportError:
        pass
    return 0 if final < history[0]["cost"] else 1


if __name__ == "__main__":
    sys.exit(main())
