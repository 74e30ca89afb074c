"""PPO (brax's trainer) on the qpjax envs: one run is an env (by registered name,
with its own and its action layer's keyword arguments), a PPO budget and a seed.

:func:`train` returns a record: the run's configuration, the raw evaluation
curve (env steps, wall time, success rate, return, mean position error), the
total wall time and whether training finished; what is read off the curve (env
steps and wall time to 90 % success, …) is ``benchmarks.learning_curves``'s.
Success is measured by brax's evaluator with the policy's mean action
(``deterministic_eval``): ``eval/episode_success`` is the fraction of eval
episodes that end within tolerance (an env's ``metrics["success"]`` is 1 only at
a successful last step). Hard-limit violations (:data:`qpjax.envs.common.VIOLATIONS`)
are counted over the training episodes, not the evaluation's: the record's
``violations``.
"""

from __future__ import annotations

import time

import jax
from jax.experimental import multihost_utils

from qpjax import envs
from qpjax.envs.brax_training import ViolationCounter, replicated_on_pmap_axis, wrap_for_brax_training

# PPO budgets: "tiny" for the test, "small" for a CPU (minutes), "full" for one GPU
CONFIGS = {
    "tiny": dict(
        num_timesteps=512,
        num_envs=8,
        batch_size=8,
        num_minibatches=2,
        unroll_length=8,
        num_updates_per_batch=1,
        num_evals=1,
        num_eval_envs=8,
    ),  # one eval, after training
    "small": dict(
        num_timesteps=300_000,
        num_envs=64,
        batch_size=64,
        num_minibatches=4,
        unroll_length=10,
        num_updates_per_batch=4,
        num_evals=11,
        num_eval_envs=64,
    ),
    # the small budget with 4x the gradient steps per env step (8 epochs of 8 minibatches)
    "small-sgd": dict(
        num_timesteps=300_000,
        num_envs=64,
        batch_size=32,
        num_minibatches=8,
        unroll_length=10,
        num_updates_per_batch=8,
        num_evals=11,
        num_eval_envs=64,
    ),
    "full": dict(
        num_timesteps=10_000_000,
        num_envs=2048,
        batch_size=512,
        num_minibatches=8,
        unroll_length=10,
        num_updates_per_batch=4,
        num_evals=21,
        num_eval_envs=512,
    ),
}
# PPO's remaining settings, the same for every env and action space
HYPERPARAMETERS = dict(
    learning_rate=3e-4,
    entropy_cost=1e-3,
    discounting=0.97,
    reward_scaling=0.1,
    normalize_observations=True,
    action_repeat=1,
    deterministic_eval=True,
)


def initialize_distributed(coordinator_address: str, num_processes: int, process_id: int) -> None:
    """Join a multi-process run (``jax.distributed.initialize``) in which :func:`train`
    trains one policy over every process's devices.

    Call it in every process before anything else uses jax; it returns when every
    process has joined. On CPUs the
    processes exchange gradients through gloo (``jax_cpu_collectives_implementation``).
    brax 0.14's PPO averages its pmapped metrics eagerly, which jax ≥ 0.9's
    shard_map-based pmap cannot do for arrays spanning processes, so this also
    selects jax's classic pmap (``jax_pmap_shmap_merge = False``). Only process 0
    evaluates (brax): the other processes' records have an empty curve.
    """
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.config.update("jax_pmap_shmap_merge", False)
    jax.distributed.initialize(coordinator_address, num_processes=num_processes, process_id=process_id)
    # a first collective now, while the processes are in step: gloo sets up its
    # context there and waits only 30 s for the others, which compiling the
    # training step on a busy machine can exceed
    multihost_utils.sync_global_devices("qpjax.envs.initialize_distributed")


def train(
    env_name: str,
    config: str = "small",
    seed: int = 0,
    env_kwargs: dict | None = None,
    timesteps: int | None = None,
    ppo_kwargs: dict | None = None,
    progress: bool = True,
    on_eval=None,
    label: str | None = None,
    with_params: bool = False,
):
    """Train one PPO policy on ``qpjax.envs.make_core(env_name, **env_kwargs)``.

    Args:
        env_name: a registered core (``"AUVStationKeepingTwist"``); an action
            layer's keyword arguments go in ``env_kwargs["layer_kwargs"]``.
        config: a key of :data:`CONFIGS` (the budget and batch sizes).
        timesteps: overrides the config's env-step budget.
        ppo_kwargs: overrides of :data:`HYPERPARAMETERS`.
        on_eval: called after every evaluation with the record so far.
        label: the run's name in the record (default: ``env_name``).
        with_params: return ``(record, params)``, ``params`` brax's
            ``(normalizer, policy, value)`` parameters.

    Returns:
        A record (a dict, JSON-ready; ``(record, params)`` with ``with_params``):
        ``label``, ``env``, ``env_kwargs``, ``config``, ``seed``, ``ppo`` (the
        budget and hyperparameters used), ``episode_steps``, ``control_dt``; ``curve``, one entry per evaluation
        ``{"step", "wall_s", "success", "reward", "position_error"}`` (env steps,
        seconds since the start, eval success rate, mean return, mean position
        error per step); ``wall_s``, seconds from the start to the return (or to
        the evaluation, for ``on_eval``'s records); ``finished`` (``False`` in
        ``on_eval``'s records). Nothing is read off the curve here:
        ``benchmarks.learning_curves.read_off`` adds env steps and wall time to
        90 % success.

    Several processes (:func:`initialize_distributed` before the call) train one
    policy together: brax's PPO splits the envs over every process's devices and
    averages the gradients over all of them.
    """
    from brax.training.agents.ppo.train import train as ppo_train  # the rl extra, heavy: at the call

    cfg = dict(CONFIGS[config])
    if timesteps is not None:
        cfg["num_timesteps"] = int(timesteps)
    hyper = dict(HYPERPARAMETERS, **(ppo_kwargs or {}))
    env = envs.make_core(env_name, **(env_kwargs or {}))
    base = env.task_env
    counter = ViolationCounter()

    def wrap(e, **kwargs):  # brax wraps the training env and the eval env: count the training episodes
        return wrap_for_brax_training(e, counter=counter if e is env else None, **kwargs)

    curve = []
    t0 = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm  # the rl extra: only where a progress bar is asked for

        bar = tqdm(total=cfg["num_timesteps"], desc=label or env_name, unit="step", leave=True)

    def record(finished=True):
        return {
            "label": label or env_name,
            "env": env_name,
            "env_kwargs": env_kwargs or {},
            "config": config,
            "seed": seed,
            "ppo": dict(cfg, **hyper),
            "episode_steps": base.episode_steps,
            "control_dt": base.control_dt,
            "curve": list(curve),
            "violations": counter.summary(),
            "wall_s": time.perf_counter() - t0,
            "finished": finished,
        }

    def progress_fn(step, metrics):
        curve.append(
            {
                "step": int(step),
                "wall_s": time.perf_counter() - t0,
                "success": float(metrics["eval/episode_success"]),
                "reward": float(metrics["eval/episode_reward"]),
                "position_error": float(metrics["eval/episode_position_error"]) / base.episode_steps,
            }
        )
        if bar is not None:
            bar.update(int(step) - bar.n)
            bar.set_postfix(success=f"{curve[-1]['success']:.2f}")
        if on_eval is not None:
            on_eval(record(finished=False))

    # brax 0.14.2's PPO replicates its state by jax.device_put_replicated (gone in jax >= 0.11),
    # then pmaps over it: on brax's pmap axis, each of its functions compiles once, not twice
    with replicated_on_pmap_axis():
        _, params, _ = ppo_train(
            environment=env,
            eval_env=_Alias(env),
            episode_length=base.episode_steps,
            wrap_env_fn=wrap,
            seed=seed,
            progress_fn=progress_fn,
            **hyper,
            **cfg,
        )
    if bar is not None:
        bar.close()
    return (record(), params) if with_params else record()


class _Alias:
    """The same env under another identity (brax's eval env, not counted)."""

    def __init__(self, env):
        self._env = env

    def __getattr__(self, name):
        if name == "__setstate__":
            raise AttributeError(name)
        return getattr(self._env, name)


def device_kind() -> str:
    """``"gpu"`` or ``"cpu"``: the platform the runs use (for result file names)."""
    return "gpu" if jax.devices()[0].platform == "gpu" else "cpu"
