"""Run with 4 virtual CPU devices (tests/test_sharding.py starts it): a batch
sharded over the devices gives the unsharded results and stays sharded."""

import os

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4").strip()

import gymnasium  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import qpjax  # noqa: E402
from qpjax import (  # noqa: E402
    constraints,
    envs,  # noqa: E402, F401  (registers the qpjax/ Gymnasium ids)
    models,
    tasks,
)

assert len(jax.devices()) == 4, jax.devices()
mesh = qpjax.sharding.batch_mesh()


def spread(out):
    """(batch spec, shard shapes) of a result: split over the 4 devices, nothing gathered."""
    return out.sharding.spec, sorted(s.data.shape for s in out.addressable_shards)


# the controller
model = models.arm3()
ctrl = qpjax.KinematicTreeController(model, dt=0.01)
ctrl.add_task("reach", tasks.BodyPositionTask("tip"), priority=0)
ctrl.add_task("posture", tasks.JointPositionTask(), priority=1, weight=0.1)
ctrl.add_constraint("velocity", constraints.JointVelocityConstraint())
c = ctrl.build()
B = 8
rng = np.random.default_rng(0)
params = jax.tree.map(lambda a: jnp.broadcast_to(a, (B,) + a.shape), c.init_params())
params["reach"] = params["reach"]._replace(
    target=jnp.asarray(rng.uniform(-0.3, 0.3, (B, 3)) + [0.3, 0, 0.4], jnp.float32)
)
data = jax.vmap(c.make_data)(jnp.asarray(model.key_qpos[0] + rng.uniform(-0.2, 0.2, (B, 3)), jnp.float32))
solve = jax.jit(jax.vmap(c.solve))
plain = solve(params, data)
sp, sd = qpjax.sharding.shard_batch((params, data), mesh)
sharded = solve(sp, sd)
np.testing.assert_allclose(np.asarray(sharded.joint_velocity), np.asarray(plain.joint_velocity), rtol=1e-5, atol=1e-6)
np.testing.assert_array_equal(np.asarray(sharded.status), np.asarray(plain.status))
spec, shapes = spread(sharded.joint_velocity)
assert spec[0] == "batch" and shapes == [(2, 3)] * 4, (spec, shapes)
try:
    qpjax.sharding.shard_batch(jnp.zeros((6, 3)), mesh)
    raise AssertionError("a batch of 6 over 4 devices must be refused")
except ValueError as e:
    assert "multiple of 4" in str(e)

# the vector env: sharded by default with several devices, equal to one device
venv = gymnasium.make_vec("qpjax/AUVStationKeeping-v0", num_envs=8, episode_seconds=0.04)
one = gymnasium.make_vec("qpjax/AUVStationKeeping-v0", num_envs=8, episode_seconds=0.04, mesh=None)
assert venv.mesh is not None and one.mesh is None
o1, _ = venv.reset(seed=2)
o2, _ = one.reset(seed=2)
np.testing.assert_array_equal(np.asarray(o1), np.asarray(o2))
actions = jnp.asarray(rng.uniform(-1, 1, (8, 8)), jnp.float32)
for _ in range(3):  # through an autoreset at the second step
    o1, r1, *_ = venv.step(actions)
    o2, r2, *_ = one.step(actions)
np.testing.assert_allclose(np.asarray(o1), np.asarray(o2), rtol=1e-5, atol=1e-6)
spec, shapes = spread(o1)
assert spec[0] == "batch" and shapes == [(2, 24)] * 4, (spec, shapes)
spec, shapes = spread(venv.state.pipeline_state.qpos)
assert spec[0] == "batch" and shapes == [(2, 7)] * 4, (spec, shapes)
print("sharded OK")
