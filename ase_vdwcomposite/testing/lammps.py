"""LAMMPS ``pair_style colloid`` on an ``ase.Atoms``: the independent cross-check of the pair sum.

Needs the pip packages ``lammps`` and ``mpich`` (the ``test`` extra).  LAMMPS's shared library
needs mpich's ``libmpi.so.12`` from the environment's ``lib`` folder; :func:`import_lammps`
preloads it so that ``LD_LIBRARY_PATH`` need not be set.

Units are LAMMPS ``metal`` (Å, eV), so numbers compare directly with
:class:`~ase_vdwcomposite.CompositeCalculator`.  Pairs inside one aggregate (molecule id = tag)
are excluded with ``neigh_modify exclude molecule/intra all``; that excludes them in every
periodic image, so compare on cells wider than cutoff + aggregate size.
"""
import ctypes
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def import_lammps():
    """Return the ``lammps.lammps`` class, preloading mpich's libmpi from this environment."""
    for d in {sys.prefix, sys.base_prefix, os.environ.get("VIRTUAL_ENV", sys.prefix)}:
        lib = Path(d) / "lib" / "libmpi.so.12"
        if lib.exists():
            ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
            break
    from lammps import lammps
    return lammps


class LammpsColloid:
    """A LAMMPS instance holding ``atoms`` with ``pair_style colloid`` (large–large, plain cutoff).

    Parameters
    ----------
    atoms : ase.Atoms
        Orthorhombic cell; tags are aggregate ids.  A 2D scene (z = 0, pbc z False) is put in a
        3D box with a fixed z boundary.
    radius, sigma, hamaker, cutoff : float
        R (Å), σ (Å), A (eV), r_c (Å), as for the calculator.
    shift : bool
        ``pair_modify shift yes`` (the calculator's ``cutoff_mode="shift"``).
    skin : float
        LAMMPS neighbour skin, Å.
    """

    def __init__(self, atoms, radius, sigma, hamaker, cutoff, shift=False, skin=2.0):
        cell = np.array(atoms.get_cell())
        if np.abs(cell - np.diag(np.diag(cell))).max() > 0:
            raise ValueError("LammpsColloid supports orthorhombic cells only")
        lammps = import_lammps()
        self.lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
        self.n = len(atoms)
        pbc = atoms.get_pbc()
        lengths = np.diag(cell)
        lo = np.zeros(3)
        hi = lengths.copy()
        bounds = []
        pos = atoms.get_positions()
        for k in range(3):
            if pbc[k]:
                bounds.append("p")
            else:
                bounds.append("f")
                lo[k] = pos[:, k].min() - cutoff
                hi[k] = pos[:, k].max() + cutoff
        with tempfile.TemporaryDirectory() as tmp:
            data = Path(tmp) / "colloid.data"
            lines = ["colloid configuration from ase_vdwcomposite", "",
                     f"{self.n} atoms", "1 atom types", ""]
            for k, ax in enumerate("xyz"):
                lines.append(f"{float(lo[k])!r} {float(hi[k])!r} {ax}lo {ax}hi")
            lines += ["", "Masses", "", "1 1.0", "", "Atoms # molecular", ""]
            tags = atoms.get_tags()
            for a in range(self.n):
                x, y, z = (float(v) for v in pos[a])
                lines.append(f"{a + 1} {int(tags[a]) + 1} 1 {x!r} {y!r} {z!r}")
            data.write_text("\n".join(lines) + "\n")
            cmds = ["units metal", "atom_style molecular", "atom_modify map array",
                    f"boundary {' '.join(bounds)}", f"read_data {data}",
                    f"pair_style colloid {float(cutoff)!r}",
                    f"pair_coeff 1 1 {float(hamaker)!r} {float(sigma)!r} "
                    f"{2.0 * radius!r} {2.0 * radius!r} {float(cutoff)!r}",
                    f"neighbor {skin!r} bin", "neigh_modify exclude molecule/intra all",
                    "neigh_modify every 1 delay 0 check yes", "thermo_style custom step pe"]
            if shift:
                cmds.append("pair_modify shift yes")
            for c in cmds:
                self.lmp.command(c)
        self.lmp.command("run 0 post no")

    def energy_forces(self):
        """(energy eV, forces (N, 3) eV/Å in atom order) of the current configuration."""
        e = self.lmp.get_thermo("pe")
        f = np.ctypeslib.as_array(self.lmp.gather_atoms("f", 1, 3)).reshape(self.n, 3)
        return float(e), f.copy()

    def time_per_evaluation(self, steps=20):
        """Wall time, s, of one force evaluation (``run`` with no integrator), one thread."""
        self.lmp.command("run 1 pre no post no")
        t0 = time.perf_counter()
        self.lmp.command(f"run {steps} pre no post no")
        return (time.perf_counter() - t0) / steps

    def close(self):
        self.lmp.close()
