"""Figures of the analysis: moved to :mod:`ase_vdwcomposite.plotting`, which holds every figure;
these names stay for existing scripts."""
from ..plotting import (LOADING, PHASE_NAMES, SYMBOLS, UNLOADING, convergence_figure, label_unit,
                        measure_figure, model_title, plot_measure, save_figure, shade_protocol,
                        structure_figure)

__all__ = ["LOADING", "PHASE_NAMES", "SYMBOLS", "UNLOADING", "convergence_figure", "label_unit",
           "measure_figure", "model_title", "plot_measure", "save_figure", "shade_protocol",
           "structure_figure"]
