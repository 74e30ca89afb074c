"""Every benchmark suite behind one command:

    python -m benchmarks                        # the suites and their result files
    python -m benchmarks SUITE [its options]    # run one (``SUITE --help`` for its options)

Each suite writes ``benchmarks/results/<stem>_<cpu|gpu>.{json,md}`` (PPO and APG:
``.json`` and ``.png``), saved after every measurement, so that a run stopped at a
time limit keeps what it measured. The problems come from :mod:`qpjax.scenarios`
(the Panda and ROV controllers and their inputs, shared with ``qpjax.demo``) and
:mod:`qpjax.testing` (random hierarchies, the float64 reference).
"""

from __future__ import annotations

import importlib
import sys

# suite -> (module, results stem, what it measures)
SUITES = {
    "peers": (
        "benchmarks.peers",
        "peers",
        "Panda controllers (1-3 levels, torque, gradient, qpax backend) and the ROV allocation beside "
        "mjx.step, qpax, mink and the seed's level-by-level loop",
    ),
    "hierarchy": (
        "benchmarks.hierarchy_throughput",
        "hierarchy_throughput",
        "solve_hierarchy alone on a 2-level arm-shaped problem, float32 and float64, beside DAQP",
    ),
    "kernel": (
        "benchmarks.kernel_throughput",
        "kernel_throughput",
        "the level solve as one Pallas kernel beside the XLA path in the shipped controllers (GPU)",
    ),
    "mink-warp": ("benchmarks.mink_warp_peer", "mink_warp", "mink-warp's constrained solver beside qpjax (GPU)"),
    "compile": ("benchmarks.compile_times", "compile_times", "trace and XLA compile time of the Panda controllers"),
    "profile": ("benchmarks.profile_device", "profile", "kernel profile of a batched controller solve"),
    "env-step": (
        "benchmarks.env_step",
        "env_step",
        "one batched env step of each registered core, raw actions beside the QP layer: compile and run",
    ),
    "freezing": (
        "benchmarks.freezing_methods",
        "freezing_methods",
        "null-space vs band freezing on random hierarchies: accuracy, speed, gradients",
    ),
    "active-freezing": (
        "benchmarks.active_freezing",
        "active_freezing",
        "freezing a solved level's strongly active rows, on and off, on the Panda",
    ),
    "collision": (
        "benchmarks.collision_avoidance",
        "collision_avoidance",
        "the 3-joint arm among obstacles, collision avoidance in closed loop beside mink; its cost per solve",
    ),
    "closed-loop": (
        "benchmarks.closed_loop",
        "closed_loop",
        "the README's Panda controller driving 512 arms for 300 ticks beside mink: targets reached, arms stuck",
    ),
    "fuzz": (
        "benchmarks.fuzz",
        "fuzz",
        "random and broken hierarchies, controller states and env actions: non-finite outputs, false claims",
    ),
    "ppo": ("benchmarks.train_ppo", "ppo_<name>_<config>", "PPO (brax) through the action layer and on raw actions"),
    "apg": ("benchmarks.train_apg", "<apg|shac>_<name>", "first-order training (APG, SHAC) through the layer"),
    "window-gradient": (
        "benchmarks.window_gradient",
        "window_gradient",
        "the return's gradient along a first-order trainer's window on the arm: spikes, joint ranges",
    ),
    "torque-excess": (
        "benchmarks.torque_excess",
        "torque_excess",
        "how far the twist layer's float32 torques go past the motors' ranges, against the status tolerance",
    ),
    "plot": ("benchmarks.plot", "peers", "log-log plots of the peers results"),
}


def usage() -> str:
    width = max(map(len, SUITES))
    lines = [__doc__.strip(), "", "suites:"]
    lines += [f"  {name:<{width}}  {what} (results/{stem}_*)" for name, (_, stem, what) in SUITES.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in SUITES:
        print(f"unknown suite {name!r}; one of: {', '.join(SUITES)}", file=sys.stderr)
        return 2
    module = importlib.import_module(SUITES[name][0])
    sys.argv = [f"python -m benchmarks {name}"] + rest
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
