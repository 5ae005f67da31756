"""ase_vdwcomposite: filler networks of carbon-black/elastomer composites in ASE.

Pair potential: :class:`Everaers` (``potentials/everaers.py``); cutoff: :class:`Cutoff`
(``potentials/cutoff.py``); neighbour list: :class:`NeighbourList` (``neighbours.py``);
ASE calculator: :class:`CompositeCalculator` (``calculators/composite.py``).
"""
from . import units
from .calculators.composite import CompositeCalculator
from .errors import AggregateError, GeometryError, OverlapError
from .neighbours import NeighbourList
from .potentials.cutoff import Cutoff
from .potentials.everaers import Everaers

__all__ = ["units", "CompositeCalculator", "Everaers", "Cutoff", "NeighbourList",
           "OverlapError", "AggregateError", "GeometryError"]
__version__ = "0.1.0"
