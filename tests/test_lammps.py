"""Cross-check of energy and per-atom forces against LAMMPS pair_style colloid.

LAMMPS comes from the pip packages ``lammps`` and ``mpich`` (the ``test`` extra).  Where it is
missing the test is skipped on a developer's machine but fails under CI (``CI`` set), so the
cross-check cannot silently vanish.
"""
import os

import numpy as np
import pytest

from ase_vdwcomposite import CompositeCalculator
from ase_vdwcomposite.build import random_composite

try:
    from ase_vdwcomposite.testing.lammps import LammpsColloid, import_lammps
    import_lammps()
    HAVE_LAMMPS = True
except Exception as exc:  # noqa: BLE001 - any import failure means "no LAMMPS"
    HAVE_LAMMPS = False
    WHY = f"LAMMPS not importable: {exc!r}"

if not HAVE_LAMMPS:
    if os.environ.get("CI"):
        raise RuntimeError(WHY + " (CI must run the LAMMPS cross-check)")
    pytest.skip(WHY, allow_module_level=True)


@pytest.mark.parametrize("dim, shift", [(2, False), (3, False), (2, True)])
def test_energy_and_forces_match_lammps(dim, shift):
    sizes = [8] * 10 + [3] * 10 + [1] * 5
    atoms = random_composite(sizes, area_fraction=0.3 if dim == 2 else 0.1, dim=dim, seed=11,
                             min_gap=0.5)
    rc = 4000.0
    assert min(atoms.cell.lengths()[:dim]) > 2 * rc  # no aggregate meets its own image
    calc = CompositeCalculator(cutoff=rc, cutoff_mode="shift" if shift else "truncate")
    atoms.calc = calc
    e, f = atoms.get_potential_energy(), atoms.get_forces()
    p = calc.parameters
    lmp = LammpsColloid(atoms, calc.radius_for(atoms), p["sigma"], p["hamaker"], rc, shift=shift)
    el, fl = lmp.energy_forces()
    lmp.close()
    assert abs(e) > 1.0  # the configuration has close contacts
    assert e == pytest.approx(el, rel=1e-12)
    assert np.abs(f - fl).max() <= 1e-10 * np.abs(f).max()
