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
    d = mujoco.MjData(model)
    d.qpos[:] = model.key_qpos[0]
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, d, jacp, None, sid)
    error = np.array([0.5, 0.0, 0.4]) - d.site_xpos[sid]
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


def _check_envs(ns):
    """Block 3: the observation is in the env's space, the reward finite, the core has the brax face."""
    env, obs, reward = ns["env"], ns["obs"], ns["reward"]
    assert env.observation_space.contains(obs)
    assert np.isfinite(reward)
    core = ns["core"]
    assert core.action_size > 0 and core.observation_size > 0 and callable(core.step)


CHECKS = [_check_hierarchy, _check_arm, _check_auv, _check_envs]


def test_readme_has_code_blocks():
    assert len(BLOCKS) == len(CHECKS)


@pytest.mark.slow
@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_code_block_runs(index):
    ns = {"__name__": "__readme__"}
    exec(compile(BLOCKS[index], f"README.md block {index}", "exec"), ns)
    CHECKS[index](ns)
