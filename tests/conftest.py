import os

import pytest

# The tests compile far more than they run. LLVM's optimisation of XLA's CPU
# code is ~40 % of a hierarchy's compile time and does not change its
# arithmetic (XLA's CPU backend sets no fast-math flags: no reassociation, no
# FMA contraction), so the tests compile without it; benchmarks and users do not.
os.environ["XLA_FLAGS"] = " ".join(
    [os.environ.get("XLA_FLAGS", ""), "--xla_backend_optimization_level=0", "--xla_llvm_disable_expensive_passes=true"]
).strip()

import jax  # noqa: E402

import qpjax  # noqa: E402, F401  (sets XLA flags before jax starts)

jax.config.update("jax_enable_x64", True)


@pytest.fixture
def python_process():
    """Run ``code`` in a fresh Python process (its own jax config and flags);
    returns the ``CompletedProcess``, asserting a zero exit status."""
    import subprocess
    import sys

    def run(code: str, env: dict | None = None, timeout: float = 300):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=timeout)
        assert out.returncode == 0, out.stderr[-3000:]
        return out

    return run
