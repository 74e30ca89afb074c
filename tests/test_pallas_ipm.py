"""The Pallas interior point (qpjax.solver.pallas_ipm) against the XLA one it
reimplements, ``jax.vmap(ipm.solve)`` with ``tolerance=None``, in interpret mode
on the CPU; and its Triton lowering for CUDA, exported from the CPU.

The levels mix feasible QPs, infeasible ones (two contradictory rows),
saturated ones (a tight box and a large cost: many active bounds) and
non-finite data, in a batch that is not a multiple of the block. In float64 the
two paths agree to 1e-10. In float32 they agree to 1e-5 over the first steps;
after ~6 steps both reach float32's noise floor, where several iterates have
residuals equal up to the rounding of the residual itself, and which one is
"least" depends on the order of floating-point sums (as it does for the XLA path
with its rows permuted): there the kernel's iterate must be as good as the XLA
path's and close to it, not the same one.
"""

import functools
import re
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import qpjax
from qpjax.solver import ipm, pallas_ipm, qp
from qpjax.testing.textbook import textbook_hierarchy
from tests.test_ipm import random_qps

ITERATIONS = 20
BLOCK = 8  # small, so that the test batches span several programs
N_FEASIBLE, N_INFEASIBLE, N_SATURATED = 9, 5, 5
NON_FINITE = 7  # lanes after the others: one non-finite entry each (see `levels`)


@functools.cache
def levels(n, p, seed=0):
    """``(Q, q, G, h)`` of ``N_FEASIBLE`` feasible, ``N_INFEASIBLE`` infeasible,
    ``N_SATURATED`` saturated and ``NON_FINITE`` non-finite levels (26: not a
    multiple of ``BLOCK``)."""
    B = N_FEASIBLE + N_INFEASIBLE + N_SATURATED + NON_FINITE
    Q, q, G, h = random_qps(seed, n, p, B)
    infeasible = slice(N_FEASIBLE, N_FEASIBLE + N_INFEASIBLE)
    G[infeasible, -2:] = 0.0  # x_0 ≤ −1 and −x_0 ≤ −1
    G[infeasible, -2, 0], G[infeasible, -1, 0], h[infeasible, -2:] = 1.0, -1.0, -1.0
    saturated = slice(N_FEASIBLE + N_INFEASIBLE, B - NON_FINITE)
    q[saturated] *= 30.0
    h[saturated, : 2 * n] = 0.05
    k = B - NON_FINITE
    q[k, 0], h[k + 1, 3], G[k + 2, 4, 1], Q[k + 3, 1, 1] = np.nan, np.nan, np.nan, np.nan
    h[k + 4, 2], h[k + 5, 2], q[k + 6, 1] = np.inf, -np.inf, np.inf
    return Q, q, G, h


def _args(n, p, dtype, lanes=slice(None)):
    return [jnp.asarray(a[lanes], dtype) for a in levels(n, p)]


@functools.cache
def _xla(n, p, dtype, iterations):
    args = _args(n, p, dtype)
    return jax.jit(jax.vmap(functools.partial(ipm.solve, iterations=iterations)))(*args)


def _kernel(args, iterations, block=BLOCK):
    return jax.jit(functools.partial(pallas_ipm.solve_batched, iterations=iterations, block=block))(*args)


def _relative_difference(out, ref):
    """Largest ``|a − b| / max(1, |b|)`` over the finite entries, after asserting that
    the two have the same NaN and the same finite entries."""
    worst = 0.0
    for a, b in zip(out, ref):
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))
        fin = np.isfinite(b)
        if fin.any():
            worst = max(worst, float(np.max(np.abs(a[fin] - b[fin]) / np.maximum(1.0, np.abs(b[fin])))))
    return worst


@pytest.mark.parametrize(
    "n,p", [(7, 20), pytest.param(14, 40, marks=pytest.mark.slow)], ids=["arm-7x20", "torque-14x40"]
)
def test_float64_matches_xla(n, p):
    out = _kernel(_args(n, p, jnp.float64), ITERATIONS)
    assert _relative_difference(out, _xla(n, p, jnp.float64, ITERATIONS)) < 1e-10
    # the non-finite lanes: NaN data gives NaN, ±inf bounds a finite solve, as in the XLA path
    finite = np.isfinite(np.asarray(out.x)).all(axis=1)[-NON_FINITE:]
    assert finite.tolist() == [False, False, False, False, True, True, False]


@pytest.mark.slow
def test_float32_steps_match_xla():
    """Before the noise floor (3 steps), every iterate of the feasible and
    non-finite levels is the XLA path's to 1e-5."""
    n, p, it = 7, 20, 3
    keep = np.r_[:N_FEASIBLE, -NON_FINITE:0]
    args = [a[keep] for a in _args(n, p, jnp.float32)]
    ref = jax.jit(jax.vmap(functools.partial(ipm.solve, iterations=it)))(*args)
    assert _relative_difference(_kernel(args, it), ref) < 1e-5


@pytest.mark.slow
@pytest.mark.parametrize("n,p", [(7, 20), (14, 40)], ids=["arm-7x20", "torque-14x40"])
def test_float32_solve_is_as_good_as_xla(n, p):
    """All 20 steps: the same NaN pattern, an iterate within 1e-3 of the XLA path's
    and a residual at most twice its (plus float32 noise)."""
    args = _args(n, p, jnp.float32)
    out, ref = _kernel(args, ITERATIONS), _xla(n, p, jnp.float32, ITERATIONS)
    assert _relative_difference(out, ref) < 1e-3
    res = jax.vmap(ipm.residual)
    r_out, r_ref = (np.asarray(res(*args, st))[:-NON_FINITE] for st in (out, ref))
    assert np.all(r_out <= 2.0 * r_ref + 1e-5), (r_out, r_ref)


def _nan_ignoring_jnp():
    """``jax.numpy`` with max and min as the Triton lowering has them (``maxnumf``,
    ``minnumf``: a NaN operand loses), elementwise and in reductions."""
    ns = types.SimpleNamespace(**{k: getattr(jnp, k) for k in dir(jnp) if not k.startswith("__")})
    ns.maximum, ns.minimum = jnp.fmax, jnp.fmin
    ns.max = lambda a, axis=None, **kw: jnp.nanmax(a, axis=axis, **kw)
    ns.min = lambda a, axis=None, **kw: jnp.nanmin(a, axis=axis, **kw)
    return ns


def test_nan_pattern_under_tritons_nan_semantics(monkeypatch):
    """The kernel's NaN handling does not rely on max/min propagating NaN (Triton's
    do not): run with NaN-ignoring max/min, it still matches the XLA path."""
    n, p = 7, 20
    ref = _xla(n, p, jnp.float64, ITERATIONS)
    nan_ignoring = _nan_ignoring_jnp()
    monkeypatch.setattr(pallas_ipm, "jnp", nan_ignoring)
    monkeypatch.setattr(ipm, "jnp", nan_ignoring)  # ipm._floor and ipm._keep_positive, called by the kernel
    assert _relative_difference(_kernel(_args(n, p, jnp.float64), ITERATIONS), ref) < 1e-10


def _count_pallas_calls(fn, *args):
    return str(jax.make_jaxpr(fn)(*args)).count("pallas_call")


@pytest.mark.slow
def test_vmap_dispatches_one_call_over_the_batch():
    """``solve`` under nested vmaps with unbatched arguments: one pallas_call over the
    flattened batch, the XLA path's iterates; unbatched, ``ipm.solve``'s."""
    n, p, A, C = 7, 20, 3, 4
    Q, q, G, h = levels(n, p)
    # Q varies along the outer axis, q along both, G along neither, h along the inner
    args = [jnp.asarray(a) for a in (Q[:A], q[: A * C].reshape(A, C, n), G[0], h[:C])]

    def nested(f):
        inner = jax.vmap(f, in_axes=(None, 0, None, 0))
        return jax.jit(jax.vmap(inner, in_axes=(0, 0, None, None)))

    kernel = nested(lambda Q, q, G, h: pallas_ipm.solve(Q, q, G, h, ITERATIONS, block=BLOCK))
    xla = nested(lambda Q, q, G, h: ipm.solve(Q, q, G, h, ITERATIONS))
    assert _count_pallas_calls(kernel, *args) == 1
    out = kernel(*args)
    assert out.x.shape == (A, C, n) and out.z.shape == (A, C, p)
    assert _relative_difference(out, xla(*args)) < 1e-10

    one = [jnp.asarray(a[0]) for a in (Q, q, G, h)]
    single = jax.jit(lambda *a: pallas_ipm.solve(*a, ITERATIONS))(*one)
    assert _relative_difference(single, ipm.solve(*one, ITERATIONS)) < 1e-10


@pytest.mark.slow
def test_gradient_with_the_kernel_selected_under_vmap():
    """``vmap(grad)`` through ``solve_qp(backend="pallas")`` (the kernel's forward pass
    inside qp.py's custom_vjp, the implicit active-set backward): one pallas_call,
    the gradients of ``backend="ipm"``."""
    n, p = 7, 20
    args = _args(n, p, jnp.float64, slice(0, 4))
    c = jnp.asarray(np.random.default_rng(1).normal(size=n))
    empty = jnp.zeros((0, n)), jnp.zeros((0,))

    def loss(backend):
        def f(Q, q, G, h):
            sol = qp.solve_qp(Q, q, G, h, *empty, iterations=ITERATIONS, tolerance=None, kappa=None, backend=backend)
            return jnp.dot(c, sol.x)

        return f

    grads = lambda f: jax.jit(jax.vmap(jax.grad(f, argnums=(0, 1, 2, 3))))
    assert _count_pallas_calls(grads(loss("pallas")), *args) == 1
    for g, g_ref in zip(grads(loss("pallas"))(*args), grads(loss("ipm"))(*args)):
        np.testing.assert_allclose(g, g_ref, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize(
    "n,p",
    [(7, 20), pytest.param(14, 40, marks=pytest.mark.slow), pytest.param(8, 16, marks=pytest.mark.slow)],
    ids=["arm-7x20", "torque-14x40", "auv-8x16"],
)
def test_cuda_lowering_is_one_triton_kernel(n, p):
    """Exported for CUDA from the CPU (interpret=False): one Triton custom call whose
    Triton IR passes Triton's verifier (its ops' power-of-two tile sizes included)."""
    from jax._src.lib.mlir import ir
    from jax._src.pallas.triton import lowering as triton_lowering

    B, block = 100, pallas_ipm.BLOCK
    shapes = [jax.ShapeDtypeStruct(s, jnp.float32) for s in ((B, n, n), (B, n), (B, p, n), (B, p))]
    fn = jax.jit(functools.partial(pallas_ipm.solve_batched, iterations=ITERATIONS, interpret=False))
    target = "__gpu$xla.gpu.triton"  # no compatibility guarantee, hence the disabled check
    exported = jax.export.export(
        fn, platforms=["cuda"], disabled_checks=[jax.export.DisabledSafetyCheck.custom_call(target)]
    )(*shapes)
    text = exported.mlir_module()
    assert re.findall(r"stablehlo\.custom_call @([\w$.]+)", text) == [target]
    grid = -(-B // block)
    assert 'name = "qpjax_ipm"' in text and f"grid_x = {grid} : i32" in text

    calls = []

    def walk(op):
        for region in op.regions:
            for blk in region.blocks:
                for o in blk.operations:
                    if o.operation.name == "stablehlo.custom_call":
                        calls.append(o)
                    walk(o.operation)

    walk(fn.trace(*shapes).lower(lowering_platforms=("cuda",)).compiler_ir("stablehlo").operation)
    [call] = calls
    ttir = ir.StringAttr(call.attributes["mhlo.backend_config"]["ir"]).value_bytes
    with triton_lowering._new_ir_context():
        module = ir.Module.parse(ttir)
        assert module.operation.verify()
        assert module.operation.get_asm().count("scf.for") == 1  # the steps: one loop, in the kernel


def test_block_must_be_a_power_of_two():
    args = _args(7, 20, jnp.float64, slice(0, 2))
    with pytest.raises(ValueError, match="power of two"):
        pallas_ipm.solve_batched(*args, ITERATIONS, block=12)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["panda-2L", "rov"])
def test_controller_with_the_kernel_gives_the_xla_commands(scenario):
    """The shipped controllers with ``backend="pallas"`` (interpret mode here) give the
    XLA path's statuses and per-level task errors, float32 1e-5. The Panda's optimum
    is unique (the posture level takes the redundancy): its joint velocities agree to
    1e-5. The ROV's 8 thrusters make a 6-D wrench and no level prices the rest, so its
    optimum is unique only in the wrench ``B f`` it makes: that agrees to 1e-5.

    The two paths are float32 in different operation orders, so a problem whose
    certificate sits at its threshold may be certified on one path and not on the
    other (one ROV problem of 32 on some CPUs): at most one status may differ, and
    there the path that calls it solved has the textbook level costs (float64)."""
    from qpjax.scenarios import panda_controller, panda_inputs, rov_controller, rov_inputs

    batch = 32
    out, wrench = {}, {}
    for backend in ("ipm", "pallas"):
        if scenario == "rov":
            _, c = rov_controller(backend=backend)
            params, data = rov_inputs(c, batch)
            out[backend] = jax.jit(jax.vmap(c.solve))(params, data)
            B = jax.jit(jax.vmap(lambda d, c=c: c.kinematics(d).B))(data)
            wrench[backend] = np.einsum("bij,bj->bi", np.asarray(B), np.asarray(out[backend].joint_force))
        else:
            _, c = panda_controller("2L", backend=backend)
            params, data = panda_inputs(c, batch)
            out[backend] = jax.jit(jax.vmap(c.solve))(params, data)
            wrench[backend] = np.asarray(out[backend].joint_velocity)
    ref, got = out["ipm"], out["pallas"]
    same = np.asarray(got.status) == np.asarray(ref.status)
    assert same.sum() >= batch - 1, (np.asarray(got.status), np.asarray(ref.status))
    assert np.mean(np.asarray(ref.status) == 0) >= 0.9
    for i in np.flatnonzero(~same):
        h = c.hierarchy(*jax.tree.map(lambda a: a[i], (params, data)))
        levels, ineq, eq = jax.tree.map(lambda a: np.asarray(a, np.float64), (h.levels, h.inequalities, h.equalities))
        costs = qpjax.level_costs(levels, textbook_hierarchy(levels, ineq, eq)[-1].x)
        for cmd in (ref, got):
            if int(cmd.status[i]) == qpjax.Status.SOLUTION_FOUND:
                u = np.asarray(cmd.joint_force if scenario == "rov" else cmd.joint_velocity, np.float64)[i]
                x = u / c.variables.scales[0] if c.variables.scales else u
                np.testing.assert_allclose(qpjax.level_costs(levels, x), costs, rtol=1e-3, atol=1e-3)
    close = lambda a, b: np.all(np.abs(a - b) <= 1e-5 * np.maximum(1.0, np.abs(b)))
    assert close(np.asarray(got.task_error)[same], np.asarray(ref.task_error)[same])
    assert close(wrench["pallas"][same], wrench["ipm"][same]), np.max(np.abs(wrench["pallas"] - wrench["ipm"])[same])
