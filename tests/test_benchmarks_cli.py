"""``python -m benchmarks``: every listed suite imports and parses its options, and the
shared scenarios reject an unknown form by name."""

import subprocess
import sys

import pytest

from qpjax import scenarios
from qpjax.errors import ConfigurationError

# one interpreter for all suites (some switch jax to float64 at import)
SCRIPT = """
import contextlib, io, sys
from benchmarks.__main__ import SUITES, main
for name in SUITES:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        try:
            main([name, "--help"])
        except SystemExit as e:
            assert e.code == 0, (name, e.code)
    assert buf.getvalue().startswith("usage: python -m benchmarks " + name), (name, buf.getvalue()[:200])
    print("ok", name)
"""


def test_every_suite_answers_help():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    from benchmarks.__main__ import SUITES

    assert out.stdout.split() == [w for name in SUITES for w in ("ok", name)]


def test_unknown_suite_and_form_are_named(capsys):
    from benchmarks.__main__ import main

    assert main(["nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown suite 'nope'" in err and "peers" in err
    with pytest.raises(ConfigurationError, match="2L-torque"):
        scenarios.panda_controller("4L")
