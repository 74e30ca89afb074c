"""Process settings at import: the XLA CPU flag is set before jax starts, and
importing qpjax after jax started without it says so."""

import os
import subprocess
import sys

import pytest

from qpjax import _startup


def _run(code):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)


@pytest.mark.skipif(not _startup._jaxlib_knows_flag(), reason="this jaxlib has no fusion-emitter flag")
def test_late_import_after_jax_started_warns_once():
    out = _run("import jax; jax.devices(); import qpjax; import qpjax.demo")
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stderr.count("jax started its backends before qpjax was imported") == 1


@pytest.mark.skipif(not _startup._jaxlib_knows_flag(), reason="this jaxlib has no fusion-emitter flag")
def test_import_first_sets_the_flag_silently():
    out = _run("import qpjax, os, jax; jax.devices(); print(os.environ['XLA_FLAGS'])")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "--xla_cpu_use_fusion_emitters=false" in out.stdout
    assert "jax started its backends" not in out.stderr


def test_import_prints_nothing_when_warp_is_absent():
    """mujoco.mjx prints two "Failed to import warp" lines where Warp is not installed;
    ``import qpjax`` (which imports MJX) leaves stdout empty, and MJX still works."""
    import importlib.util

    if importlib.util.find_spec("warp") is not None:
        pytest.skip("warp is installed here")
    code = "import qpjax, qpjax.envs; from mujoco import mjx; print(mjx.put_model.__name__)"
    out = _run(code)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout == "put_model\n"
    assert "Failed to import" not in out.stderr
