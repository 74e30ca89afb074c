"""The public API is typed: every function, method and constructor that
``qpjax`` exports (and the built controllers' methods, rotations, sharding)
annotates its parameters and its return type (``py.typed`` ships them)."""

import inspect

import qpjax
from qpjax.controllers.auv import BuiltAUVController
from qpjax.controllers.kinematic_tree import BuiltKinematicTreeController


def _public_callables():
    for name in qpjax.__all__:
        obj = getattr(qpjax, name)
        if inspect.isfunction(obj):
            yield name, obj
        elif inspect.isclass(obj) and not issubclass(obj, (tuple, int)):  # NamedTuples and enums: generated
            for m, f in inspect.getmembers(obj, inspect.isfunction):
                if not m.startswith("_") or m == "__init__":
                    yield f"{name}.{m}", f
    for cls in (BuiltKinematicTreeController, BuiltAUVController):
        for m, f in inspect.getmembers(cls, inspect.isfunction):
            if not m.startswith("_"):
                yield f"{cls.__name__}.{m}", f
    for mod in (qpjax.rotation, qpjax.sharding):
        for m, f in inspect.getmembers(mod, inspect.isfunction):
            if f.__module__ == mod.__name__ and not m.startswith("_"):
                yield f"{mod.__name__}.{m}", f


def test_public_api_is_annotated():
    missing = []
    for who, fn in _public_callables():
        sig = inspect.signature(fn)
        for p, v in sig.parameters.items():
            if p not in ("self", "cls") and v.kind not in (v.VAR_POSITIONAL, v.VAR_KEYWORD):
                if v.annotation is inspect.Parameter.empty:
                    missing.append(f"{who}({p})")
        if sig.return_annotation is inspect.Signature.empty:
            missing.append(f"{who} -> ?")
    assert not missing, missing
    assert len(list(_public_callables())) > 20  # the walk found the API
