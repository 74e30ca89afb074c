"""Sharding a batch of robots over all local devices (``jax.sharding``; no pmap).

Every qpjax solve is independent per robot, so a batch sharded along its
leading axis stays sharded through ``jit(vmap(controller.solve))`` and through
a jitted environment step: XLA partitions the computation by its inputs'
shardings and nothing is gathered onto one device.

    mesh = qpjax.sharding.batch_mesh()                  # all local devices, axis "batch"
    params, data = qpjax.sharding.shard_batch((params, data), mesh)
    cmd = jax.jit(jax.vmap(controller.solve))(params, data)   # sharded like its inputs

The batch size must be a multiple of the device count.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from qpjax.errors import ShapeError

AXIS = "batch"


def batch_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """A 1-D mesh named ``"batch"`` over ``devices`` (default: all local devices)."""
    devices = jax.local_devices() if devices is None else list(devices)
    return Mesh(np.asarray(devices), (AXIS,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Leading axis split over the mesh, the rest replicated."""
    return NamedSharding(mesh, PartitionSpec(AXIS))


def shard_batch(tree: Any, mesh: Mesh | None = None) -> Any:
    """Place every array of ``tree`` (leading axis = the batch) split over ``mesh``.

    Raises ``ValueError`` when a leaf's leading axis is not a multiple of the
    number of devices, naming its shape.
    """
    mesh = batch_mesh() if mesh is None else mesh
    count = mesh.devices.size
    sharding = batch_sharding(mesh)

    def put(a):
        if np.ndim(a) == 0 or np.shape(a)[0] % count:
            raise ShapeError(
                f"cannot shard an array of shape {np.shape(a)} over {count} devices: its leading "
                f"(batch) axis must be a multiple of {count}"
            )
        return jax.device_put(a, sharding)

    return jax.tree.map(put, tree)
