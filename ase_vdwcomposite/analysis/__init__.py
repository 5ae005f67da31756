"""Network analysis of filler structures: tunnelling models, graphs, measures, trajectories.

* :mod:`.tunnelling` — conduction models g(d): :class:`Threshold`, :class:`Simmons`,
  :class:`Custom` (any callable).
* :mod:`.network` — contacts of a frame, the electrical network of aggregates, networkx graphs
  (the particle interaction graph, particle contacts, aggregates).
* :mod:`.resistance` — exact (subtraction-free) effective resistances and periodic conductance.
* :mod:`.measures` — k̄, σ̄, ρ̄, components, percolation, two-terminal conductance:
  :func:`network_measures`; :func:`sigmabar_estimate` (σ̄ from sampled pairs, with its error
  bar, for networks too large for all pairs).
* :mod:`.trajectory` — :func:`analyze_trajectory`, ensembles, CSV tables.
* :mod:`.fit` — Prony-series fits with uncertainties.
* :mod:`ase_vdwcomposite.plotting` — figures (matplotlib; PNG and PDF; not imported here).

Lengths in Å, barriers in eV, areas in Å²; conductances in the model's unit g (Threshold: 1,
Simmons: S), so σ̄ is in g·Å.
"""
from .fit import PronyFit, constant_segments, fit_prony, prony_series
from .measures import (compute_measures, measure_names, measure_units, network_measures,
                       sigmabar_estimate)
from .network import (Contacts, ElectricalNetwork, electrical_graph, electrical_network,
                      interaction_graph, particle_graph)
from .resistance import effective_resistances, periodic_conductance
from .trajectory import (Table, analyze_ensemble, analyze_frames, analyze_trajectory,
                         column_name, ensemble_table)
from .tunnelling import Custom, GapError, Simmons, Threshold

__all__ = ["network_measures", "compute_measures", "measure_names", "measure_units",
           "sigmabar_estimate",
           "Threshold", "Simmons", "Custom", "GapError",
           "Contacts", "ElectricalNetwork", "electrical_network", "electrical_graph",
           "particle_graph", "interaction_graph", "effective_resistances", "periodic_conductance",
           "analyze_trajectory", "analyze_frames", "analyze_ensemble", "ensemble_table",
           "Table", "column_name", "fit_prony", "PronyFit", "prony_series",
           "constant_segments"]
