"""Moved to :mod:`ase_vdwcomposite.geometry`; this name stays for existing scripts."""
from ..geometry import Scene

__all__ = ["Scene"]
