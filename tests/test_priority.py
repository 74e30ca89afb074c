import pytest

import qpjax


def test_priority_subtasks_follow_parent():
    a = qpjax.Priority(2)
    b, c = a.subtask(0), a.subtask(1)
    assert (a.real, b.real, c.real) == (2, 2, 3)
    a.local = 0
    assert (a.real, b.real, c.real) == (0, 0, 1)
    assert (b.minimum, c.minimum) == (0, 0)


def test_priority_never_above_parent():
    parent = qpjax.Priority(5)
    for local in range(4):
        assert parent.subtask(local).real >= parent.real
    with pytest.raises(ValueError):
        qpjax.Priority(-1)
    with pytest.raises(TypeError):
        qpjax.Priority(1.5)


def test_task_weight_multiplies():
    a = qpjax.TaskWeight(2.0)
    b = a.subtask(0.5)
    c = b.subtask(3.0)
    assert (a.real, b.real, c.real) == (2.0, 1.0, 3.0)
    a.local = 4.0
    assert (b.real, c.real) == (2.0, 6.0)
    assert qpjax.TaskWeight().real == 1.0
    with pytest.raises(ValueError, match=">= 0"):
        qpjax.TaskWeight(-1.0)
