"""Constraints: each lowers to inequality rows ``G x ≤ h`` that hold on every level."""

from qpjax.constraints.base import Constraint, ConstraintRows
from qpjax.constraints.body import BodyVelocityConstraint
from qpjax.constraints.collision import CollisionAvoidanceConstraint, CollisionAvoidanceParams
from qpjax.constraints.joint import (
    JointAccelerationConstraint,
    JointBrakingConstraint,
    JointBrakingParams,
    JointForceConstraint,
    JointPositionConstraint,
    JointVelocityConstraint,
)
from qpjax.constraints.thrust import ThrustLimitConstraint, ThrustRateConstraint

__all__ = [
    "BodyVelocityConstraint",
    "CollisionAvoidanceConstraint",
    "CollisionAvoidanceParams",
    "Constraint",
    "ConstraintRows",
    "JointAccelerationConstraint",
    "JointBrakingConstraint",
    "JointBrakingParams",
    "JointForceConstraint",
    "JointPositionConstraint",
    "JointVelocityConstraint",
    "ThrustLimitConstraint",
    "ThrustRateConstraint",
]
