"""Rigid aggregates: body coordinates (``bodies.py``) and the ASE constraint (``constraint.py``)."""
from .bodies import (
           RigidBodies,
           group,
           left_jacobian,
           rotation_angles,
           rotation_matrices,
)
from .constraint import RigidAggregates

__all__ = [
           "RigidAggregates",
           "RigidBodies",
           "group",
           "left_jacobian",
           "rotation_angles",
           "rotation_matrices",
]
