"""Network analysis of filler structures: tunnelling models and resistor networks.

* :mod:`.tunnelling` — conduction models g(d): :class:`Threshold`, :class:`Simmons`,
  :class:`Custom` (any callable).
* :mod:`.resistance` — exact (subtraction-free) effective resistances and periodic conductance.

Lengths in Å, barriers in eV, areas in Å²; conductances in the model's unit g (Threshold: 1,
Simmons: S).
"""
from .resistance import effective_resistances, periodic_conductance
from .tunnelling import Custom, GapError, Simmons, Threshold

__all__ = ["Threshold", "Simmons", "Custom", "GapError", "effective_resistances",
           "periodic_conductance"]
