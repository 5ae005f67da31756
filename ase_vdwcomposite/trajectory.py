"""Reading frames back with the rigid-aggregate constraint rebuilt.

Trajectories are plain ASE files (``ase.io.Trajectory``): ``ase.io.read``, ``ase gui`` and
``ase db`` read them with only ASE installed, because :class:`RigidAggregates` is not written
(see ``rigid/constraint.py``).  Everything needed to rebuild it is in each frame: tags (aggregate
ids), positions and ``info['radius']``.
"""
from ase.io import read

from .rigid.constraint import RigidAggregates


def read_frame(path, index=-1, rigid=True):
    """One frame of a trajectory/structure file (default the last), with
    :class:`RigidAggregates` attached unless ``rigid=False``."""
    atoms = read(path, index=index)
    if rigid:
        RigidAggregates.attach(atoms)
    return atoms


def read_frames(path, index=":", rigid=True):
    """Frames of a trajectory (an ``ase.io.read`` index string or slice), each with
    :class:`RigidAggregates` attached unless ``rigid=False``."""
    frames = read(path, index=index)
    if not isinstance(frames, list):
        frames = [frames]
    if rigid:
        for atoms in frames:
            RigidAggregates.attach(atoms)
    return frames
