"""Rigid aggregates: body coordinates (``bodies.py``), the ASE constraint (``constraint.py``),
the energy over rigid-body coordinates (``jacobian.py``, ``system.py``) and the minimisers
(``minimise.py``, ``optimizer.py``), and ``RigidBodyFilter`` for ASE's optimisers
(``filter.py``)."""
from .bodies import RigidBodies, group, left_jacobian, rotation_angles, rotation_matrices
from .constraint import RigidAggregates
from .filter import RigidBodyFilter
from .minimise import METHODS, MinimiseResult, minimise
from .optimizer import RigidNewton
from .system import RigidSystem

__all__ = ["METHODS", "MinimiseResult", "RigidAggregates", "RigidBodies", "RigidBodyFilter",
           "RigidNewton",
           "RigidSystem", "group", "left_jacobian", "minimise", "rotation_angles",
           "rotation_matrices"]
