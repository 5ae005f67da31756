"""ase_vdwcomposite: filler networks of carbon-black/elastomer composites in ASE.

Pair potential: :class:`Everaers` (``potentials/everaers.py``); cutoff: :class:`Cutoff`
(``potentials/cutoff.py``); neighbour list: :class:`NeighbourList` (``neighbours.py``);
ASE calculator: :class:`CompositeCalculator` (``calculators/composite.py``); viscoelastic bonds:
:class:`Prony` (``potentials/prony.py``), :class:`BondState`, :func:`create_bonds`,
:func:`advance` (``calculators/bonds.py``); structures: ``build.composite`` (``build/``); rigid
aggregates: :class:`RigidAggregates` (``rigid/``); strain runs: ``protocols.run_strain``
(``protocols/``).
"""
__version__ = "0.2.0"

from . import units
from .calculators.bonds import BondState, advance, create_bonds
from .calculators.composite import CompositeCalculator
from .errors import AggregateError, GeometryError, OverlapError
from .neighbours import NeighbourList
from .potentials.cutoff import Cutoff
from .potentials.everaers import Everaers
from .potentials.prony import Prony
from .rigid import RigidAggregates, RigidNewton, minimise

__all__ = ["units", "RigidAggregates", "RigidNewton", "minimise", "CompositeCalculator", "Everaers", "Cutoff", "NeighbourList",
           "OverlapError", "AggregateError", "GeometryError", "Prony", "BondState",
           "create_bonds", "advance"]
