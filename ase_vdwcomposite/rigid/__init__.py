"""Rigid aggregates: body coordinates (``bodies.py``), the ASE constraint (``constraint.py``),
the energy over rigid-body coordinates (``jacobian.py``, ``system.py``; the step bound's kernels
``path_bound.py``), the minimisers
(``minimise.py`` the front door; ``newton/`` trust-region Newton with curved steps,
``lbfgs.py``, ``scipy_adapter.py``, ``handover.py`` the minimum test after a gradient method;
``optimizer.py`` as an ASE optimiser), and ``RigidBodyFilter`` for ASE's optimisers
(``filter.py``)."""
from .bodies import RigidBodies, group, left_jacobian, rotation_angles, rotation_matrices
from .constraint import RigidAggregates
from .filter import RigidBodyFilter
from .minimise import METHODS, minimise
from .newton import NewtonOptions
from .optimizer import RigidNewton
from .result import MinimiseResult
from .system import RigidSystem

__all__ = ["METHODS", "MinimiseResult", "NewtonOptions", "RigidAggregates", "RigidBodies",
           "RigidBodyFilter", "RigidNewton", "RigidSystem", "group", "left_jacobian", "minimise",
           "rotation_angles", "rotation_matrices"]
