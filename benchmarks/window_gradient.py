"""The gradient a first-order trainer sees along its window, on the 3-joint arm
through the twist layer (``ArmReachTwist(robot="arm3", differentiable=True)``,
the precision-bonus reward of the SHAC and PPO runs), float32.

Each of ``--envs`` arms starts from a reset state and holds one random action
(uniform in ``[−1, 1]³``: twists that drive some joints to their ranges) for
``--horizon`` control steps. With ``R_H = Σ_{t<H} γᵗ r_t`` the window's return,
the exact reverse-mode derivative ``g_t = ∂R_H / ∂a_t`` (through every MJX step
and every QP of the layer) is taken for every step ``t`` of one window of
length ``H_max`` (a shorter window ``H`` is the same rollout with ``γᵗ`` masked
to 0 from ``t = H``: one compiled function for every ``H``). Reported:

* per window length ``H``: the norm of the gradient of ``R_H`` with respect
  to the whole action sequence, its median and largest over the envs and the
  ratio of the two (a few envs with huge gradients: the spikes an optimiser
  clips), and the norm of the mean over envs against the mean norm (how much
  the envs' gradients agree: 1 when all point the same way, ``1/√N`` when
  they are independent);
* per step ``t`` back from the end of the longest window, the median and
  largest ``|g_t|`` over the envs, split by whether the arm is within
  ``--margin`` rad of a joint range at step ``t`` (where the layer's
  position and braking rows can be active, and the command's derivative
  along the blocked direction vanishes or jumps).

    python -m benchmarks window-gradient [--envs 64] [--horizon 200] [--margin 0.1]

Writes ``benchmarks/results/window_gradient_<cpu|gpu>.{json,md}``.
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

WINDOWS = (5, 10, 25, 50, 100)


def rollout_gradients(env, states, actions, weights, margin: float):
    """Per env: ``(g (H, a), near (H,))``: ``g_t = ∂(Σ_t w_t r_t)/∂a_t``
    for the held ``actions (a,)`` plus a zero perturbation at every step, and
    whether a joint is within ``margin`` of its range after step ``t``."""
    task = env.task_env
    H = weights.shape[0]

    def window_return(delta, s0, action):
        def body(s, x):
            d, w = x
            s = env.step(s, action + d)
            q = s.pipeline_state.qpos
            gap = jnp.min(jnp.where(task.limited, jnp.minimum(q - task.q_low, task.q_high - q), jnp.inf))
            return s, (w * s.reward, gap < margin)

        _, (wr, near) = jax.lax.scan(body, s0, (delta, weights))
        return jnp.sum(wr), near

    def one(s0, action):
        delta = jnp.zeros((H, action.shape[0]), action.dtype)
        return jax.grad(window_return, has_aux=True)(delta, s0, action)

    return jax.vmap(one)(states, actions)


def window_rows(g_of_h: dict) -> list[dict]:
    rows = []
    for H, g in g_of_h.items():
        flat = g.reshape(g.shape[0], -1)
        norms = np.linalg.norm(flat, axis=1)
        med = float(np.median(norms))
        rows.append(
            {
                "window": H,
                "median_norm": med,
                "max_norm": float(norms.max()),
                "max_over_median": float(norms.max() / med) if med > 0 else float("inf"),
                "agreement": float(np.linalg.norm(flat.mean(axis=0)) / max(norms.mean(), 1e-30)),
                "nonfinite_envs": int(np.sum(~np.isfinite(norms))),
            }
        )
    return rows


def step_rows(
    g: np.ndarray, near: np.ndarray, buckets=((0, 5), (5, 10), (10, 25), (25, 50), (50, 100), (100, 200))
) -> list[dict]:
    """``|g_t|`` by steps back from the window's end, split by a joint near its range."""
    H = g.shape[1]
    mag = np.linalg.norm(g, axis=2)  # (N, H)
    back = H - 1 - np.arange(H)  # steps back from the last
    rows = []
    for lo, hi in buckets:
        cols = (back >= lo) & (back < hi)
        if not cols.any():
            continue
        row = {"steps_back": f"{lo}–{hi - 1}"}
        for name, sel in (("free", ~near[:, cols]), ("near", near[:, cols])):
            m = mag[:, cols][sel]
            row[f"{name}_share"] = float(sel.mean())
            row[f"{name}_median"] = float(np.median(m)) if m.size else float("nan")
            row[f"{name}_max"] = float(m.max()) if m.size else float("nan")
        rows.append(row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--horizon", type=int, default=100, help="the longest window (control steps)")
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--margin", type=float, default=0.05, help="rad from a joint range counted as near it")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    env = envs.make_core("ArmReachTwist", robot="arm3", differentiable=True, precision_bonus=1.0, episode_seconds=2.0)
    if args.horizon > env.task_env.episode_steps:
        raise SystemExit(f"--horizon {args.horizon} is longer than an episode ({env.task_env.episode_steps} steps)")
    k_reset, k_act = jax.random.split(jax.random.PRNGKey(args.seed))
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(k_reset, args.envs))
    actions = jax.random.uniform(k_act, (args.envs, env.action_size), jnp.float32, -1.0, 1.0)
    grads = jax.jit(rollout_gradients, static_argnums=(0, 4))
    windows = sorted({H for H in WINDOWS if H <= args.horizon} | {args.horizon})
    g_of_h, near = {}, None
    for H in windows:
        w = jnp.where(jnp.arange(args.horizon) < H, args.gamma ** jnp.arange(args.horizon), 0.0).astype(jnp.float32)
        g, nr = grads(env, states, actions, w, args.margin)
        g_of_h[H] = np.asarray(g)[:, :H]
        near = np.asarray(nr)
        print(f"H={H}: median |∂R/∂a| {np.median(np.linalg.norm(g_of_h[H].reshape(args.envs, -1), axis=1)):.3g}")
    wr = window_rows(g_of_h)
    sr = step_rows(g_of_h[max(windows)], near[:, : max(windows)])
    env_info = environment()
    lines = [
        "# The gradient along a first-order trainer's window (arm3, twist layer)",
        "",
        f"{env_info['device']}, {env_info['date']}; `python -m benchmarks window-gradient "
        f"{' '.join(argv if argv is not None else sys.argv[1:])}`. {args.envs} arms from reset states, each "
        f"holding one random action, γ = {args.gamma}; float32.",
        "",
        "The norm of ∂R_H/∂(a_0 … a_{H−1}) over the envs:",
        "",
    ]
    lines += markdown_table(
        wr,
        [
            ("window H", "window", "d"),
            ("median", "median_norm", ".3g"),
            ("largest", "max_norm", ".3g"),
            ("largest / median", "max_over_median", ".3g"),
            ("‖mean‖ / mean ‖·‖", "agreement", ".3f"),
            ("non-finite envs", "nonfinite_envs", "d"),
        ],
    )
    lines += [
        "",
        f"|∂R_{max(windows)}/∂a_t| by steps back from the window's end; `near`: a joint within "
        f"{args.margin} rad of its range after step t:",
        "",
    ]
    lines += markdown_table(
        sr,
        [
            ("steps back", "steps_back", "s"),
            ("free share", "free_share", ".2f"),
            ("free median", "free_median", ".3g"),
            ("free largest", "free_max", ".3g"),
            ("near share", "near_share", ".2f"),
            ("near median", "near_median", ".3g"),
            ("near largest", "near_max", ".3g"),
        ],
    )
    save("window_gradient", {"environment": env_info, "windows": wr, "steps": sr}, "\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
