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


@pytest.mark.slow
@pytest.mark.skipif(not _startup._jaxlib_knows_flag(), reason="this jaxlib has no fusion-emitter flag")
def test_late_import_after_jax_started_warns_once():
    out = _run("import jax; jax.devices(); import qpjax; import qpjax.demo")
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stderr.count("jax started its backends before qpjax was imported") == 1


@pytest.mark.slow
@pytest.mark.skipif(not _startup._jaxlib_knows_flag(), reason="this jaxlib has no fusion-emitter flag")
def test_late_import_warns_again_at_the_first_solve_only():
    code = (
        "import jax; jax.devices(); import qpjax, warnings; warnings.simplefilter('always');"
        "from qpjax import tasks; m = qpjax.models.arm3();"
        "c = qpjax.KinematicTreeController(m, dt=0.01); c.add_task('p', tasks.JointPositionTask()); c = c.build();"
        "p, d = c.init_params(), c.make_data(); c.solve(p, d); c.solve(p, d)"
    )
    out = _run(code)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stderr.count("jax started its backends before qpjax was imported") == 2


def test_readme_imports_qpjax_before_jax():
    """The README's own blocks follow its advice: qpjax before jax."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for block in re.findall(r"```python\n(.*?)```", readme, flags=re.S):
        lines = [ln for ln in block.splitlines() if re.match(r"(import|from) (jax|qpjax)\b", ln)]
        if any(re.match(r"(import|from) jax\b", ln) for ln in lines):
            assert re.match(r"(import|from) qpjax\b", lines[0]), block[:200]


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


@pytest.mark.slow
def test_compilation_cache_is_on_in_its_directory_and_can_be_turned_off(tmp_path):
    """A compiled program lands in ``$QPJAX_CACHE_DIR`` (a second run loads it);
    ``QPJAX_COMPILATION_CACHE=0`` writes nothing."""
    code = (
        "import qpjax, jax, numpy as np\n"
        "print(jax.config.jax_compilation_cache_dir)\n"
        "A = np.random.default_rng(0).normal(size=(24, 40, 40))\n"
        "f = jax.jit(lambda A: jax.vmap(lambda a: qpjax.solve_hierarchy([qpjax.LeastSquares(a, a[0])]).x)(A))\n"
        "f(A).block_until_ready()\n"
    )
    base = {k: v for k, v in os.environ.items() if not k.startswith(("QPJAX_", "JAX_COMPILATION"))}
    on, off = tmp_path / "on", tmp_path / "off"
    for path, extra in ((on, {}), (off, {"QPJAX_COMPILATION_CACHE": "0"})):
        env = dict(base, QPJAX_CACHE_DIR=str(path), **extra)
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
        assert out.returncode == 0, out.stderr[-2000:]
    assert on.is_dir() and any(on.iterdir())
    assert not off.exists() or not any(off.iterdir())
