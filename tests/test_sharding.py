"""Sharding over several devices, on 4 virtual CPU devices in a subprocess (the
device count is fixed when jax starts): sharded results equal unsharded ones and
the batch stays split through a jitted solve and a jitted env step."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # compile-heavy: the full suite only (`pytest -m "not slow"` skips it)

SCRIPT = Path(__file__).resolve().parent / "scripts" / "sharded_check.py"


def test_sharded_batch_equals_unsharded_and_stays_sharded():
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, str(SCRIPT)], capture_output=True, text=True, env=env, timeout=540)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "sharded OK" in out.stdout
