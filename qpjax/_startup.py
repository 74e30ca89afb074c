"""Process settings qpjax needs before jax and mujoco are first imported.

**XLA flag.**
XLA's CPU fusion emitters make MJX kinematics 30-2000x slower on CPU
(measured: Panda kinematics at batch 1024, 9.2 s per batch by default,
4.3 ms with the flag). The flag only affects the CPU backend. It must be in
``XLA_FLAGS`` before the XLA backend starts; importing :mod:`qpjax` first does
that. jaxlib 0.11 no longer knows the flag and aborts on it, so it is set only
for the jaxlib releases that have it (< 0.11). If jax was imported and used
before qpjax, set ``XLA_FLAGS=--xla_cpu_use_fusion_emitters=false`` yourself;
importing qpjax after jax started its backends without the flag warns
(``RuntimeWarning``), and again at a controller's first solve, since the
slowdown is otherwise silent.

**Headless rendering.** On Linux without ``DISPLAY``, ``MUJOCO_GL`` defaults to
``egl`` (MuJoCo's offscreen renderer through EGL, used by ``qpjax.envs.GymEnv.render``)
when an EGL library is installed; mujoco reads it when first imported (and its
import fails outright if ``MUJOCO_GL=egl`` names a library that is not there,
as on a GPU node without ``libEGL``). A value already set is kept.

**Compilation cache.** JAX's persistent compilation cache is on, in
``~/.cache/qpjax/jax`` (``$QPJAX_CACHE_DIR``; a directory set through JAX's own
``JAX_COMPILATION_CACHE_DIR`` or ``jax.config`` is kept): a second run of the
same controller, env or test loads its compiled programs instead of
compiling them again. ``QPJAX_COMPILATION_CACHE=0`` turns it off.

**MJX's import.** ``mujoco.mjx`` prints ``Failed to import warp: No module named
'warp'`` (and the same for ``mujoco_warp``) on every import where the optional
Warp backend is not installed; qpjax imports it once with those two lines
dropped. Any other output of that import, a broken Warp install's included, is kept.
"""

import contextlib
import ctypes.util
import io
import os
import sys
import warnings
from importlib import metadata

_FLAG = "--xla_cpu_use_fusion_emitters=false"


def _jaxlib_knows_flag() -> bool:
    try:
        major, minor = (int(p) for p in metadata.version("jaxlib").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return False
    return (major, minor) < (0, 11)


def _backends_started() -> bool:
    """Whether jax has already created its XLA backends (then ``XLA_FLAGS`` is read)."""
    bridge = sys.modules.get("jax._src.xla_bridge")
    return bool(bridge is not None and getattr(bridge, "_backends", None))


_SLOW_CPU = (
    f"jax started its backends before qpjax was imported, without {_FLAG}: MJX on the CPU now runs "
    "30-2000x slower (XLA_FLAGS shows the flag, but it is read only when jax starts). Import qpjax "
    f"before using jax, or set XLA_FLAGS={_FLAG} in the environment."
)
# whether the CPU backend runs without the flag, and whether a controller has warned of it
_slow_cpu = {"started_without_flag": False, "warned_at_solve": False}


def ensure_cpu_flags() -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" not in flags and _jaxlib_knows_flag():
        os.environ["XLA_FLAGS"] = (flags + " " + _FLAG).strip()
        if _backends_started():
            _slow_cpu["started_without_flag"] = True
            warnings.warn(_SLOW_CPU, RuntimeWarning, stacklevel=3)


def warn_at_first_solve() -> None:
    """Repeat the slow-CPU warning once, at a controller's first solve (the import's
    warning scrolls by in a notebook; the solve is where the time goes)."""
    if _slow_cpu["started_without_flag"] and not _slow_cpu["warned_at_solve"]:
        _slow_cpu["warned_at_solve"] = True
        import jax

        if jax.default_backend() == "cpu":
            warnings.warn(_SLOW_CPU, RuntimeWarning, stacklevel=4)


def ensure_headless_gl() -> None:
    if sys.platform == "linux" and not os.environ.get("DISPLAY") and ctypes.util.find_library("EGL"):
        os.environ.setdefault("MUJOCO_GL", "egl")


def import_mjx_quietly() -> None:
    """Import ``mujoco.mjx`` without its "warp is not installed" lines on stdout."""
    if "mujoco.mjx" in sys.modules:
        return
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        import mujoco.mjx  # noqa: F401
    for line in buf.getvalue().splitlines():
        if not (line.startswith("Failed to import") and "No module named 'warp'" in line):
            print(line)


def compilation_cache_wanted() -> bool:
    """False when ``QPJAX_COMPILATION_CACHE`` turns the cache off (``0``, ``off``, ``false``, ``no``)."""
    return os.environ.get("QPJAX_COMPILATION_CACHE", "1").strip().lower() not in ("0", "off", "false", "no")


def enable_compilation_cache() -> None:
    """JAX's persistent compilation cache in qpjax's cache directory (module docstring)."""
    if not compilation_cache_wanted():
        return
    import jax

    if jax.config.jax_compilation_cache_dir:  # the user's choice
        return
    default = os.path.join(os.path.expanduser("~"), ".cache", "qpjax", "jax")
    path = os.environ.get("QPJAX_CACHE_DIR", default)
    try:
        os.makedirs(path, exist_ok=True)
    except OSError:
        return  # a read-only home: no cache, as before
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
