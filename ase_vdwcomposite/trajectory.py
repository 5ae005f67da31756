"""Reading frames back with the rigid-aggregate constraint rebuilt (kept for scripts that import
it from here; the frame definition and its readers live in :mod:`ase_vdwcomposite.frames`).

Trajectories are plain ASE files: ``ase.io.read``, ``ase gui`` and ``ase db`` read them with only
ASE installed, because :class:`RigidAggregates` is not written (see ``rigid/constraint.py``).
Everything needed to rebuild it is in each frame: tags (aggregate ids), positions and
``info['radius']``.
"""
from .frames import read_frame, read_frames

__all__ = ["read_frame", "read_frames"]
