"""The on-disk trace cache (:mod:`qpjax.trace_cache`): a warm call deserializes
the program instead of tracing it, returns what ``fn`` computes (numpy is the
reference), and anything that changes the program — key, shapes, dtypes, an
unreadable file, the cache turned off — traces again."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import qpjax
from qpjax import trace_cache


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setattr(trace_cache, "directory", lambda: tmp_path)
    return tmp_path


def _counted():
    traces = []

    def fn(x, p):
        traces.append(x.shape)  # runs only while tracing
        return {"y": jnp.sin(x) @ p["w"] + p["b"], "n": jnp.sum(x**2)}

    return fn, traces


def _reference(x, p):
    return {"y": np.sin(x) @ p["w"] + p["b"], "n": np.sum(x**2)}


def test_a_warm_call_loads_the_program_instead_of_tracing(cache):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4, 3))
    p = {"w": rng.normal(size=(3, 2)), "b": rng.normal(size=2)}
    fn, traces = _counted()

    cold = trace_cache.jit(fn, x, p, key="test")
    assert len(traces) == 1
    assert len(list(cache.glob("*.jaxexport"))) == 1
    out = cold(x, p)
    assert len(traces) == 1  # the exported program is called, not fn

    fresh, fresh_traces = _counted()  # a new function object: jax's in-memory trace cache cannot answer
    warm = trace_cache.jit(fresh, x, p, key="test")
    assert fresh_traces == []  # loaded from disk
    x2 = rng.normal(size=(4, 3))  # new values of the same shapes: the same program
    for f in (cold, warm):
        got, want = f(x2, p), _reference(x2, p)
        np.testing.assert_allclose(np.asarray(got["y"]), want["y"], rtol=1e-12)
        np.testing.assert_allclose(float(got["n"]), want["n"], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(out["y"]), _reference(x, p)["y"], rtol=1e-12)
    with pytest.raises(qpjax.errors.ArgumentTypeError, match="but this program was traced for"):
        warm(x, {"w": p["w"]})  # another tree structure: refused by name, not a shape error inside


def test_key_shape_dtype_and_a_damaged_file_each_trace_again(cache):
    rng = np.random.default_rng(1)
    x = rng.normal(size=(4, 3))
    p = {"w": rng.normal(size=(3, 2)), "b": rng.normal(size=2)}

    def traced(*args, key):  # whether a fresh function was traced (not loaded) for these
        fn, traces = _counted()
        trace_cache.jit(fn, *args, key=key)
        return len(traces) == 1

    assert traced(x, p, key="a")
    assert not traced(x, p, key="a")
    assert traced(x, p, key="b")
    assert traced(x[:2], p, key="a")
    assert traced(x.astype(np.float32), p, key="a")
    assert len(list(cache.glob("*.jaxexport"))) == 4

    path = cache / f"{trace_cache.program_digest('a', (x, p))}.jaxexport"
    path.write_bytes(path.read_bytes()[:100])  # truncated
    assert traced(x, p, key="a")
    assert trace_cache._load(path) is not None  # rewritten whole
    fn, _ = _counted()
    again = trace_cache.jit(fn, x, p, key="a")
    np.testing.assert_allclose(np.asarray(again(x, p)["y"]), _reference(x, p)["y"], rtol=1e-12)


def test_off_is_plain_jit_and_a_key_is_required(tmp_path, monkeypatch):
    monkeypatch.setenv("QPJAX_COMPILATION_CACHE", "0")
    assert trace_cache.directory() is None
    fn, traces = _counted()
    x, p = np.ones((2, 3)), {"w": np.ones((3, 1)), "b": np.zeros(1)}
    f = trace_cache.jit(fn, x, p, key="off")
    assert traces == []  # plain jax.jit traces at the first call
    np.testing.assert_allclose(np.asarray(f(x, p)["y"]), _reference(x, p)["y"])
    assert isinstance(f, type(jax.jit(fn)))
    with pytest.raises(TypeError, match="key must be a non-empty string"):
        trace_cache.jit(fn, x, p, key="")


def test_the_source_digest_covers_the_package_and_the_envs():
    import importlib.util
    from pathlib import Path

    assert len(trace_cache.source_digest()) == 64
    envs = importlib.util.find_spec("qpjax.envs")
    assert envs is not None and envs.submodule_search_locations
    assert any((Path(p) / "shac.py").exists() for p in envs.submodule_search_locations)


_PROCESS = """
import sys
import qpjax
import jax, jax.numpy as jnp, numpy as np
from qpjax import trace_cache
import mujoco
from mujoco import mjx
model = mujoco.MjModel.from_xml_string(
    "<mujoco><worldbody><body><joint type='hinge'/><geom size='0.1'/></body></worldbody></mujoco>")
traced = []
def fn(m, b, d):
    traced.append(1)
    a = m @ m.T + jnp.eye(4)
    return {"x": jnp.linalg.solve(a, b), "l": jnp.linalg.cholesky(a), "d": d.replace(qpos=d.qpos + 1.0)}
rng = np.random.default_rng(int(sys.argv[1]))
m, b = rng.normal(size=(4, 4)).astype(np.float32), rng.normal(size=4).astype(np.float32)
d = mjx.make_data(mjx.put_model(model))  # a custom pytree: its structure is keyed and restored
out = trace_cache.jit(fn, m, b, d, key="linalg")(m, b, d)
assert type(out["d"]) is type(d) and float(out["d"].qpos[0]) == 1.0
a = m.astype(np.float64) @ m.T + np.eye(4)
np.testing.assert_allclose(np.asarray(out["x"]), np.linalg.solve(a, b), rtol=1e-4, atol=1e-5)
np.testing.assert_allclose(np.asarray(out["l"]), np.linalg.cholesky(a), rtol=1e-4, atol=1e-5)
print("traced" if traced else "loaded")
"""


@pytest.mark.slow  # two new processes
def test_a_new_process_loads_and_runs_a_linear_algebra_program(tmp_path):
    """The warm path as a user meets it: a second process finds the program of
    the same arguments (an ``mjx.Data`` among them, whose tree prints object
    addresses), loads it and runs LAPACK factorizations it never lowered itself
    (jax 0.9.2 crashed there until the kernels were bound), matching numpy's
    float64 solve."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, QPJAX_CACHE_DIR=str(tmp_path), JAX_ENABLE_X64="0")
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    runs = [
        subprocess.run(
            [sys.executable, "-c", _PROCESS, str(seed)], env=env, capture_output=True, text=True, timeout=120
        )
        for seed in (0, 1)
    ]
    for r in runs:
        assert r.returncode == 0, r.stderr[-2000:]
    assert [r.stdout.split()[-1] for r in runs] == ["traced", "loaded"]
    assert len(list((tmp_path / trace_cache.SUBDIRECTORY).glob("*.jaxexport"))) == 1
