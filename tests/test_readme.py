"""Every Python code block of the README runs as written (each in a fresh
namespace, as a user would paste it), and what it computes is checked against an
independent reference: the float64 textbook hierarchy for the QP block, C
MuJoCo's kinematics for the arm, the model's ranges for the AUV, Gymnasium's
spaces for the envs."""

import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def _site(model, q, name):
    """``(position (3,), Jacobian (3, nv))`` of site ``name`` at ``q`` (C MuJoCo)."""
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, d, jacp, None, sid)
    return d.site_xpos[sid].copy(), jacp


def _check_hierarchy(ns):
    """Block 0: 256 two-level problems in a box; every solved problem's level
    costs match the textbook optimum (checked on the first 8)."""
    import qpjax
    from qpjax.testing import textbook

    sol, levels, box = ns["sol"], ns["levels"], ns["box"]
    x, status = np.asarray(sol.x), np.asarray(sol.status)
    assert x.shape == (256, 7) and np.all(np.isfinite(x))
    assert np.mean(status == qpjax.Status.SOLUTION_FOUND) > 0.95
    assert np.all(np.abs(x) <= 1 + 1e-3)  # the box holds
    for i in range(8):
        pick = lambda a: a if a is None or not np.ndim(a) else np.asarray(a)[i]  # a scalar weight is shared
        lv = [[qpjax.LeastSquares(*map(pick, t)) for t in level] for level in levels]
        ineq = [qpjax.Inequality(np.asarray(box.G)[i], np.asarray(box.h)[i])]
        ref = textbook.textbook_hierarchy(lv, ineq)
        if status[i] == qpjax.Status.SOLUTION_FOUND:
            costs = [textbook.level_cost(level, x[i]) for level in lv]
            assert textbook.lexicographic(costs, [r.cost for r in ref], 1e-2) == 0


def _check_arm(ns):
    """Block 1: the Panda's command moves the TCP towards the target (C MuJoCo's
    site Jacobian) within the joint velocity limits."""
    import qpjax

    cmd, model = ns["cmd"], ns["model"]
    v = np.asarray(cmd.joint_velocity, np.float64)
    assert v.shape == (7,) and np.all(np.isfinite(v))
    assert int(cmd.status) == qpjax.Status.SOLUTION_FOUND
    pos, jacp = _site(model, model.key_qpos[0], "tcp")
    error = np.array([0.5, 0.0, 0.4]) - pos
    assert error @ (jacp @ v) > 0.5 * np.linalg.norm(error) * np.linalg.norm(jacp @ v)
    limits = np.asarray(ns["params"]["velocity"].maximum)
    assert np.all(np.abs(v) <= limits * (1 + 1e-3))


def _check_auv(ns):
    """Block 2: one finite thrust per thruster within its ctrlrange, written to the thrusters' ctrl."""
    import qpjax

    cmd, model, data = ns["cmd"], ns["model"], ns["data"]
    f = np.asarray(cmd.thrust)
    assert f.shape == (8,) and np.all(np.isfinite(f))
    assert int(cmd.status) == qpjax.Status.SOLUTION_FOUND
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    assert np.all(f >= lo - 1e-3 * np.abs(lo)) and np.all(f <= hi + 1e-3 * np.abs(hi))
    np.testing.assert_allclose(np.asarray(data.ctrl), f, rtol=1e-6, atol=1e-6)


def _check_collision(ns):
    """Block 3: a certified command after which no pair of the collision
    constraint is nearer than ``d_min`` (C MuJoCo's ``mj_geomDistance`` at
    ``q + dt v``), and that moves the tip towards the target (``mj_jacSite``)."""
    import qpjax

    cmd, model, controller = ns["cmd"], ns["model"], ns["controller"]
    assert int(cmd.status) == qpjax.Status.SOLUTION_FOUND
    v = np.asarray(cmd.joint_velocity, np.float64)
    q = np.asarray(ns["q"], np.float64)
    pairs = set(controller.spec.constraints["collision"].geom_ids)
    assert len(pairs) == 7
    d = mujoco.MjData(model)
    for qq, floor in ((q, 0.044), (q + 0.01 * v, 0.01)):  # the arm starts 4.4 cm from the ball
        d.qpos[:] = qq
        mujoco.mj_kinematics(model, d)
        least = min(mujoco.mj_geomDistance(model, d, a, b, 1.0, None) for a, b in pairs)
        assert least >= floor - 1e-3, least
    pos, jacp = _site(model, q, "tip")
    error = np.array([0.3, 0.15, 0.45]) - pos
    assert error @ (jacp @ v) > 0


def _check_envs(ns):
    """Block 4: the observation is in the env's space, the reward finite, the core has the brax face."""
    env, obs, reward = ns["env"], ns["obs"], ns["reward"]
    assert env.observation_space.contains(obs)
    assert np.isfinite(reward)
    core = ns["core"]
    assert core.action_size > 0 and core.observation_size > 0 and callable(core.step)


CHECKS = [_check_hierarchy, _check_arm, _check_auv, _check_collision, _check_envs]


def test_readme_has_code_blocks():
    assert len(BLOCKS) == len(CHECKS)


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_code_block_runs(index):
    ns = {"__name__": "__readme__"}
    exec(compile(BLOCKS[index], f"README.md block {index}", "exec"), ns)
    CHECKS[index](ns)
