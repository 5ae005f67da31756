"""Strain protocols: deformation gradients (:mod:`.deformation`), schedules of steps and the
runner that deforms, advances the viscoelastic history, minimises and records every step
(:mod:`.strain`); the ``vdwcomposite strain`` command (:mod:`.cli`)."""
from .deformation import (Deformation, JammedError, biaxial, deform, deformed_cell,
                          isochoric_uniaxial, simple_shear, uniaxial)
from .strain import (Protocol, Segment, StrainResult, hold, ramp, readable_frames, resume_strain,
                     run_strain, step_frame)

__all__ = ["Deformation", "JammedError", "biaxial", "deform", "deformed_cell",
           "isochoric_uniaxial", "simple_shear", "uniaxial", "Protocol", "Segment",
           "StrainResult", "hold", "ramp", "readable_frames", "resume_strain", "run_strain",
           "step_frame"]
