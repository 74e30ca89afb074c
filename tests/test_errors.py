"""One error family: every ``raise`` in ``qpjax/`` and ``envs/`` raises a
:class:`qpjax.QpjaxError` subclass (or a documented protocol exception), read
from the source."""

import ast
import inspect
import pathlib

import qpjax
from qpjax import errors

ROOT = pathlib.Path(__file__).resolve().parents[1]
FAMILY = {name for name, obj in vars(errors).items() if inspect.isclass(obj) and issubclass(obj, errors.QpjaxError)}
# protocol exceptions: an abstract method, a module's __getattr__, a script's exit
PROTOCOL = {"NotImplementedError", "AttributeError", "SystemExit"}


def _raised_name(node: ast.Raise):
    exc = node.exc
    if isinstance(exc, ast.Call):
        exc = exc.func
    if isinstance(exc, ast.Attribute):
        return exc.attr
    if isinstance(exc, ast.Name):
        return exc.id
    return None


def _raises():
    for path in sorted([*(ROOT / "qpjax").rglob("*.py"), *(ROOT / "envs").rglob("*.py")]):
        tree = ast.parse(path.read_text(), filename=str(path))
        parents = {}
        for node in ast.walk(tree):
            for child in ast.iter_child_nodes(node):
                parents[child] = node
        for node in ast.walk(tree):
            if isinstance(node, ast.Raise) and node.exc is not None:
                func = node
                while func in parents and not isinstance(func, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    func = parents[func]
                yield path.relative_to(ROOT), node.lineno, _raised_name(node), getattr(func, "name", None)


def test_every_raise_is_a_qpjax_error():
    found = list(_raises())
    assert len(found) > 50  # the walk sees the library's raises
    wrong = [
        f"{path}:{line} raises {name}"
        for path, line, name, func in found
        if name not in FAMILY and not (name in PROTOCOL and (name != "AttributeError" or func == "__getattr__"))
    ]
    assert not wrong, "\n".join(wrong)


def test_the_family_is_caught_as_qpjax_error_and_as_the_builtin():
    assert issubclass(errors.ArgumentTypeError, qpjax.QpjaxError) and issubclass(errors.ArgumentTypeError, TypeError)
    assert issubclass(errors.UsageError, qpjax.QpjaxError) and issubclass(errors.UsageError, RuntimeError)
    for name in FAMILY:
        assert issubclass(getattr(errors, name), ValueError)
