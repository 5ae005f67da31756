"""Moved to :mod:`ase_vdwcomposite.testing.numerical`; this name stays for existing scripts."""
from .testing.numerical import numerical_forces, numerical_hessian, numerical_stress

__all__ = ["numerical_forces", "numerical_hessian", "numerical_stress"]
