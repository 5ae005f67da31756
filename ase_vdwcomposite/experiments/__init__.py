"""The paper's experiments end to end (``vdwcomposite paper <experiment>``).

* :mod:`.ensemble` — independent members run in parallel: local processes or a Dask cluster,
  skip-finished on rerun, retries and failure reports (:mod:`._demo`: tiny member functions for
  tests and examples);
* :mod:`.runs` — the members: one strain run of one seed (:class:`StrainCase`), one analysis;
* :mod:`.phenomena` — rise, decay, time constants and secondary peak of ρ̄, measured;
* :mod:`.paper` — the presets (:class:`Experiment`, :func:`run_experiment`);
* :mod:`.report` — figures and the Markdown report; :mod:`.cli` — the ``paper`` sub-command.
"""
from .ensemble import EnsembleError, EnsembleReport, Member, run_members
from .paper import EXPERIMENTS, Experiment, paper_models, run_experiment
from .phenomena import Phases, phenomena
from .runs import StrainCase

__all__ = ["Member", "EnsembleReport", "EnsembleError", "run_members", "EXPERIMENTS",
           "Experiment", "run_experiment", "paper_models", "StrainCase", "Phases", "phenomena"]
