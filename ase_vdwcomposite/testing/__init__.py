"""Test helpers that ship with the package (as matscipy's ``numerical.py``), for this package's
tests and for users checking their own terms: finite-difference forces, stress and Hessian
(``numerical.py``), and LAMMPS ``pair_style colloid`` as an independent reference of the pair sum
(``lammps.py``; needs the ``lammps`` extra), effective resistances in arbitrary precision
(``reference.py``; needs mpmath) and Markdown tables as rows (``markdown.py``)."""
from .markdown import find_row, table_rows
from .numerical import numerical_forces, numerical_hessian, numerical_stress
from .reference import mp_resistances

__all__ = ["find_row", "mp_resistances", "numerical_forces", "numerical_hessian", "numerical_stress",
           "table_rows"]
