"""ASE plumbing: pair sums, Hessian assembly, the energy's terms and the Calculator.

:class:`CompositeCalculator` (``composite.py``) is the ASE calculator; its terms are the van der
Waals pair sum :class:`VdWTerm` (``vdw.py``, with :class:`PairHessian`, the pair values a
Hessian reduction takes) and the viscoelastic bonds :class:`BondTerm` of a :class:`BondState`
(``bonds.py``: :func:`create_bonds`, :func:`advance`); :class:`HessianPattern` (``hessian.py``)
assembles particle Hessians as scipy BSR.
"""
from .bonds import BondState, BondTerm, advance, create_bonds
from .composite import CompositeCalculator
from .hessian import HessianPattern
from .vdw import PairHessian, VdWTerm

__all__ = ["BondState", "BondTerm", "CompositeCalculator", "HessianPattern", "PairHessian",
           "VdWTerm", "advance", "create_bonds"]
