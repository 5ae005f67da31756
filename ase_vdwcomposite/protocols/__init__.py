"""Strain protocols: deformation gradients (:mod:`.deformation`), schedules of steps as data
(:mod:`.schedule`) and the runner that deforms, advances the viscoelastic history, minimises
and records every step (:mod:`.runner`); the frames it writes are defined in
:mod:`ase_vdwcomposite.frames`, the ``vdwcomposite strain`` command in
:mod:`ase_vdwcomposite.cli.strain`."""
from ..frames import readable_frames
from .deformation import (Deformation, JammedError, biaxial, deform, deformed_cell,
                          isochoric_uniaxial, simple_shear, uniaxial)
from .runner import RunSettings, StrainResult, resume_strain, run_strain, step_frame
from .schedule import Protocol, Segment, hold, ramp

__all__ = ["Deformation", "JammedError", "biaxial", "deform", "deformed_cell",
           "isochoric_uniaxial", "simple_shear", "uniaxial", "Protocol", "RunSettings",
           "Segment", "StrainResult", "hold", "ramp", "readable_frames", "resume_strain",
           "run_strain", "step_frame"]
