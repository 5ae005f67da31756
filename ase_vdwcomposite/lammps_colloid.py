"""Moved to :mod:`ase_vdwcomposite.testing.lammps`; this name stays for existing scripts."""
from .testing.lammps import LammpsColloid, import_lammps

__all__ = ["LammpsColloid", "import_lammps"]
