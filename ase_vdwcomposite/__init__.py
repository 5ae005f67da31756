"""ase_vdwcomposite: filler networks of carbon-black/elastomer composites in ASE.

Pair potential: :class:`Everaers` (``potentials/everaers.py``); cutoff: :class:`Cutoff`
(``potentials/cutoff.py``); neighbour list: :class:`NeighbourList` (``neighbours.py``);
ASE calculator: :class:`CompositeCalculator` (``calculators/composite.py``); structures:
``build.composite`` (``build/``); rigid aggregates: :class:`RigidAggregates` (``rigid/``).
"""
__version__ = "0.1.0"

from . import units
from .calculators.composite import CompositeCalculator
from .errors import AggregateError, GeometryError, OverlapError
from .neighbours import NeighbourList
from .potentials.cutoff import Cutoff
from .potentials.everaers import Everaers
from .rigid import RigidAggregates, RigidNewton, minimise

__all__ = ["units", "RigidAggregates", "RigidNewton", "minimise", "CompositeCalculator", "Everaers", "Cutoff", "NeighbourList",
           "OverlapError", "AggregateError", "GeometryError"]
