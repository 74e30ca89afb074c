"""Tasks: each lowers to weighted least-squares rows ``(A, b, w)`` on the controller's
variables. One file per family: ``body.py``, ``joint.py``, ``generic.py``, and
``vehicle.py`` for the AUV controller."""

from qpjax.tasks.base import Task, TaskTerm
from qpjax.tasks.body import (
    BodyAccelerationTask,
    BodyForceTask,
    BodyOrientationTask,
    BodyPoseTask,
    BodyPositionTask,
    BodyVelocityTask,
)
from qpjax.tasks.generic import GenericTask
from qpjax.tasks.joint import JointAccelerationTask, JointForceTask, JointPositionTask, JointVelocityTask
from qpjax.tasks.vehicle import LeastThrustTask, VehicleForceTask, VehiclePoseTask, VehicleVelocityTask

__all__ = [
    "BodyAccelerationTask",
    "BodyForceTask",
    "BodyOrientationTask",
    "BodyPoseTask",
    "BodyPositionTask",
    "BodyVelocityTask",
    "GenericTask",
    "JointAccelerationTask",
    "JointForceTask",
    "JointPositionTask",
    "JointVelocityTask",
    "LeastThrustTask",
    "Task",
    "TaskTerm",
    "VehicleForceTask",
    "VehiclePoseTask",
    "VehicleVelocityTask",
]
