"""Ensembles of independent simulations run in parallel (:mod:`.ensemble`): local processes or a
Dask cluster, skip-finished on rerun, retries and failure reports. :mod:`._demo` holds tiny member
functions for tests and examples."""
from .ensemble import EnsembleError, EnsembleReport, Member, run_members

__all__ = ["Member", "EnsembleReport", "EnsembleError", "run_members"]
