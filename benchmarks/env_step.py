"""What one env step costs: the registered cores (:func:`qpjax.envs.make_core`),
raw actions beside the QP action layer, compile and run measured apart.

Each row jits a ``lax.scan`` of ``unroll`` steps of ``vmap(core.step)`` over
``batch`` envs with a constant action, the way PPO's rollout runs it (brax's
``unroll_length`` 10), from envs reset by ``vmap(core.reset)``:

* ``trace s``, ``lower s``, ``compile s``: a fresh function, JAX's persistent
  compilation cache off;
* ``µs per env-step``: the best of ``repeats`` timed calls of the compiled scan,
  divided by ``unroll × batch``; ``env steps/s`` its inverse.

    python -m benchmarks env-step                                   # CPU: batch 256
    python -m benchmarks env-step --envs ArmReach ArmReachTwist --batches 2048   # GPU, PPO's full config

Writes ``benchmarks/results/env_step_<cpu|gpu>.{json,md}`` after every row.
"""

import argparse
import sys
import time

import jax
import jax.numpy as jnp

import qpjax  # noqa: F401  (XLA flags before jax starts)
from benchmarks.common import environment, markdown_table, save
from benchmarks.compile_times import timed_compile
from qpjax import envs

ENVS = ("ArmReach", "ArmReachTwist", "AUVStationKeeping", "AUVStationKeepingTwist")
COLUMNS = [
    ("env", "env", "s"),
    ("batch", "batch", "d"),
    ("trace s", "trace_s", ".2f"),
    ("lower s", "lower_s", ".2f"),
    ("compile s", "compile_s", ".2f"),
    ("jaxpr equations", "equations", "d"),
    ("µs per env-step", "us_per_env_step", ".3f"),
    ("env steps/s", "env_steps_per_s", ".3g"),
]


def rollout(core, unroll: int):
    """``(state, action) -> state``: ``unroll`` steps of ``vmap(core.step)``, the action held."""
    step = jax.vmap(core.step)

    def run(state, action):
        return jax.lax.scan(lambda s, _: (step(s, action), None), state, None, length=unroll)[0]

    return run


def row(name: str, batch: int, unroll: int, repeats: int) -> dict:
    core = envs.make_core(name)
    state = jax.jit(jax.vmap(core.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
    action = jnp.zeros((batch, core.action_size), state.obs.dtype)
    timing, *_, compiled = timed_compile(rollout(core, unroll), state, action)
    out = {"env": name, "batch": batch, "unroll": unroll, **timing}
    jax.block_until_ready(compiled(state, action))  # first call: transfers, allocation
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(compiled(state, action))
        best = min(best, time.perf_counter() - t)
    out["us_per_env_step"] = best / (unroll * batch) * 1e6
    out["env_steps_per_s"] = unroll * batch / best
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--envs", nargs="+", default=list(ENVS), choices=sorted(envs.CORES))
    ap.add_argument("--batches", nargs="+", type=int, default=[256])
    ap.add_argument("--unroll", type=int, default=10, help="steps per jitted call (PPO's unroll_length)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_compilation_cache", False)  # fresh compiles, not the persistent cache's
    env = environment()
    header = [
        "# Env step cost",
        "",
        f"{env['device']} ({env['cpu_count']} cores), {env['date']}; `python -m benchmarks env-step "
        f"{' '.join(argv if argv is not None else sys.argv[1:])}`. A jitted `lax.scan` of {args.unroll} "
        "steps of the batched step, constant action; compile on a fresh function (no persistent cache); float32.",
        "",
    ]
    rows = []
    for batch in args.batches:
        for name in args.envs:
            rows.append(row(name, batch, args.unroll, args.repeats))
            print({k: v for k, v in rows[-1].items()}, flush=True)
            table = "\n".join(header + markdown_table(rows, COLUMNS)) + "\n"
            save("env_step", {"environment": env, "rows": rows}, table, quiet=True)
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
