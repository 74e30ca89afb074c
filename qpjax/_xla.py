"""XLA flags qpjax needs, set before jax is first imported.

XLA's CPU fusion emitters make MJX kinematics 30-2000x slower on CPU
(measured: Panda kinematics at batch 1024, 9.2 s per batch by default,
4.3 ms with the flag). The flag only affects the CPU backend, so it is
harmless on GPUs. It must be in ``XLA_FLAGS`` before the XLA backend starts;
importing :mod:`qpjax` first does that. If jax was imported and used before
qpjax, set ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` yourself.
"""

import os

_FLAG = "--xla_cpu_use_fusion_emitters=false"


def ensure_cpu_flags() -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" not in flags:
        os.environ["XLA_FLAGS"] = (flags + " " + _FLAG).strip()
