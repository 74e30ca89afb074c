"""Traced programs kept on disk, so that a warm run skips Python tracing too.

JAX's persistent compilation cache (on by default, :mod:`qpjax._startup`) keeps
the *compiled* program, but every process still traces the Python function and
lowers it before it can look the program up. For a rollout through an unrolled
controller and MJX's physics that is most of a warm start
(``docs/performance.md``).

:func:`jit` traces a function once per key and argument shapes, stores the
traced program (``jax.export``'s serialized StableHLO, with the pickled tree
structure of its results) in
``<compilation cache dir>/qpjax-traced/``, and in a later process deserializes
it instead of tracing; XLA then finds the compiled program in the persistent
cache. The file name is a SHA-256 of:

* ``key`` — the caller's name for everything the function closes over that is
  not qpjax's source (the model, the controller's options, a batch size, ...);
* the arguments' tree structure, shapes and dtypes;
* the bytes of every file of the ``qpjax`` package (and ``qpjax.envs``), so
  that a changed controller never loads a stale program;
* the jax, jaxlib and mujoco versions, the platform and ``jax_enable_x64``.

A program that cannot be read back (a truncated file, another jax's format) is
traced again and rewritten. With the compilation cache off
(``QPJAX_COMPILATION_CACHE=0``, or no cache directory), or without
``flatbuffers`` (jax.export's serializer), :func:`jit` is plain :func:`jax.jit`.
Exported programs are not differentiable: use it for rollouts and evaluation,
not inside a gradient.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import pickle
import tempfile
from importlib import metadata
from pathlib import Path

import jax
import numpy as np
from jax import export

from qpjax._startup import compilation_cache_wanted
from qpjax.errors import ArgumentTypeError

SUBDIRECTORY = "qpjax-traced"


def directory() -> Path | None:
    """Where traced programs are kept: beside JAX's compiled ones; ``None`` when off."""
    if not compilation_cache_wanted():
        return None
    root = jax.config.jax_compilation_cache_dir
    return Path(root) / SUBDIRECTORY if root else None


@functools.cache
def source_digest() -> str:
    """SHA-256 over the files of the ``qpjax`` package and of ``qpjax.envs`` (paths and bytes)."""
    roots = [Path(__file__).resolve().parent]
    spec = importlib.util.find_spec("qpjax.envs")
    if spec is not None and spec.submodule_search_locations:
        roots += [Path(p).resolve() for p in spec.submodule_search_locations]
    h = hashlib.sha256()
    for root in dict.fromkeys(roots):
        for path in sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "none"


def program_digest(key: str, args: tuple) -> str:
    """The file name of ``key``'s program for arguments like ``args`` (module docstring)."""
    leaves, tree = jax.tree.flatten(args)
    avals = [(tuple(np.shape(x)), str(getattr(x, "dtype", type(x).__name__))) for x in leaves]
    try:
        structure = hashlib.sha256(pickle.dumps(tree)).hexdigest()  # str(tree) can hold object addresses
    except (pickle.PicklingError, TypeError, AttributeError):
        structure = str(tree)
    parts = [
        key,
        structure,
        repr(avals),
        source_digest(),
        *(f"{p}={_version(p)}" for p in ("jax", "jaxlib", "mujoco")),
        jax.default_backend(),
        f"x64={bool(jax.config.jax_enable_x64)}",
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


@functools.cache
def _can_serialize() -> bool:
    """Whether ``jax.export`` can serialize here (it needs ``flatbuffers``, a dependency of qpjax)."""
    return importlib.util.find_spec("flatbuffers") is not None


@functools.cache
def _initialize_linalg_kernels() -> None:
    """Lower one small factorization, so that jaxlib fills in its LAPACK kernels.

    jaxlib binds the CPU's LAPACK routines when it first *lowers* a linalg op; a
    deserialized program only calls them, and in a process that lowered none
    it crashes (segmentation fault, jax 0.9.2). Lowering, without compiling,
    costs milliseconds."""
    jax.jit(jax.numpy.linalg.cholesky).lower(np.eye(1, dtype=np.float32))


def _load(path: Path):
    """``(exported, output tree)`` from a file written by :func:`_store`; ``None`` if unreadable."""
    try:
        blob = path.read_bytes()
        n = int.from_bytes(blob[:8], "little")
        out_tree = pickle.loads(blob[8 : 8 + n])
        return export.deserialize(bytearray(blob[8 + n :])), out_tree
    except Exception:  # absent, truncated, another format: whatever the parsers raise, trace again
        return None


def _store(path: Path, exported, out_tree) -> None:
    """One file: the output tree's pickle (8-byte length first), then the serialized program."""
    try:
        tree = pickle.dumps(out_tree)
        blob = len(tree).to_bytes(8, "little") + tree + bytes(exported.serialize())
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)  # atomic: a concurrent reader sees the old file or the new one
    except (OSError, pickle.PicklingError, TypeError, AttributeError):
        pass  # a read-only cache or an output tree that does not pickle: the next run traces again


def jit(fn, *args, key: str):
    """``jax.jit(fn)`` for arguments shaped like ``args``, its trace kept on disk.

    The program is exported over the flattened arguments and results (custom
    pytrees such as ``mjx.Data`` need no serialization of their own); the
    results' tree structure is stored beside it.

    Args:
        fn: a pure function of arrays (pytrees of arrays in and out).
        *args: example arguments (arrays or ``jax.ShapeDtypeStruct``s): the
            returned function takes arguments of the same tree structure, shapes
            and dtypes.
        key: names what ``fn`` closes over beyond qpjax's source (module docstring).

    Returns:
        A jitted function; on a warm run it was deserialized, not traced.
    """
    if not isinstance(key, str) or not key:
        raise ArgumentTypeError(f"key must be a non-empty string naming what fn closes over, got {key!r}")
    where = directory()
    if where is None or not _can_serialize():
        return jax.jit(fn)
    path = where / f"{program_digest(key, args)}.jaxexport"
    in_leaves, in_tree = jax.tree.flatten(args)
    loaded = _load(path)
    if loaded is None:
        out_trees = []

        def flat(*leaves):
            out = fn(*jax.tree.unflatten(in_tree, leaves))
            out_leaves, out_tree = jax.tree.flatten(out)
            out_trees.append(out_tree)
            return out_leaves

        exported = export.export(jax.jit(flat))(*in_leaves)
        loaded = exported, out_trees[0]
        _store(path, *loaded)
    exported, out_tree = loaded
    _initialize_linalg_kernels()

    def call(*call_args):
        leaves, tree = jax.tree.flatten(call_args)
        if tree != in_tree:
            raise ArgumentTypeError(f"arguments of tree structure {tree}, but this program was traced for {in_tree}")
        return jax.tree.unflatten(out_tree, exported.call(*leaves))

    return jax.jit(call)
