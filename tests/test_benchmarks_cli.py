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


def test_torque_excess_counts_steps_past_a_range_by_their_largest_joint():
    """Two joints of range [−1, 1] (span 2), three steps of two envs: the excess
    is the largest over the joints, as a fraction of the span; 1e-6 of it is the
    counters' slack (``qpjax.envs.common.saturated``)."""
    import numpy as np

    from benchmarks.torque_excess import excess_row

    low, high = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    tau = np.array(
        [
            [[0.5, 1.0], [1.0 + 1e-6, 0.0]],  # at the limit; past it by 5e-7 of the span: not counted
            [[1.002, -1.01], [0.0, 0.0]],  # past by 1e-3 and 5e-3 of the span: 5e-3 on joint 1
            [[0.0, 0.0], [-1.0 - 4e-4, 0.0]],  # past by 2e-4 on joint 0
        ]
    )
    status = np.array([[0, 0], [1, 0], [0, 2]])
    row = excess_row("test", tau, status, low, high)
    assert (row["steps"], row["past_steps"]) == (6, 2)
    assert row["past_statuses"] == {1: 1, 2: 1}
    assert row["past_joint"] == [1, 1]
    np.testing.assert_allclose(row["q1"], 5e-3)
    np.testing.assert_allclose(row["q0.5"], (5e-3 + 2e-4) / 2)
    assert row["statuses"] == {0: 4, 1: 1, 2: 1}
