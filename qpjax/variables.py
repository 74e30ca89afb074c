"""The optimization variable ``x``: named blocks in a fixed order, decided at build time.

A kinematic-tree controller has at most ``joint_velocity`` (``v``) and
``joint_force`` (``τ``), each of size ``nc`` (controlled joints); a block exists
only if a task or constraint uses it. Tasks and constraints give their rows per
block, and :meth:`Variables.assemble` places them in ``x``'s columns.
"""

from dataclasses import dataclass

import jax
import jax.numpy as jnp

JOINT_VELOCITY = "joint_velocity"
JOINT_FORCE = "joint_force"
ORDER = (JOINT_VELOCITY, JOINT_FORCE)


@dataclass(frozen=True)
class Variables:
    """Blocks of ``x``. ``scales`` gives each block's unit: the physical value is
    ``scale × x_block`` (e.g. the kinematic-tree controller solves for ``dt τ``, an
    impulse, so that ``v`` and ``τ`` have comparable magnitudes in the QP)."""

    names: tuple[str, ...]
    size: int  # of each block
    scales: tuple[float, ...] | None = None

    def scale(self, name: str) -> float:
        return 1.0 if self.scales is None else self.scales[self.names.index(name)]

    @property
    def n(self) -> int:
        return self.size * len(self.names)

    def __contains__(self, name) -> bool:
        return name in self.names

    def offset(self, name: str) -> int:
        return self.names.index(name) * self.size

    def assemble(self, blocks: dict, rows: int, dtype) -> jax.Array:
        """``(rows, n)`` matrix from ``{block name: (rows, size) matrix}``, each matrix
        acting on the block's physical value."""
        parts = [
            blocks[name] * self.scale(name) if name in blocks else jnp.zeros((rows, self.size), dtype)
            for name in self.names
        ]
        return jnp.concatenate(parts, axis=1)

    def get(self, x: jax.Array, name: str) -> jax.Array:
        """The physical value of block ``name`` in ``x``."""
        o = self.offset(name)
        return self.scale(name) * x[o : o + self.size]
