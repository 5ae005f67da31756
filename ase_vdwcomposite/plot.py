"""Pictures of 2D frames: moved to :mod:`ase_vdwcomposite.plotting`, which holds every figure;
these names stay for existing scripts."""
from .plotting import label_colours, plot_structure, save_structure

__all__ = ["label_colours", "plot_structure", "save_structure"]
