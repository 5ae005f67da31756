"""The strain protocol, re-exported in one place: the schedule (:mod:`.schedule`: segments and
protocols as data), the runner (:mod:`.runner`: one trajectory frame per step, bit-identical
resume) and the frames (:mod:`ase_vdwcomposite.frames`).  Scripts import from here."""
from ..frames import read_state_frame as read_frame
from ..frames import readable_frames
from .runner import (FORMAT, FORMATS, LOG_LEGEND, RELAX_GTOL, START_MAXITER, STEP_GTOL,
                     RunSettings, StrainResult, resume_strain, run_strain, start_frame,
                     step_frame)
from .schedule import Protocol, Segment, hold, ramp

__all__ = ["FORMAT", "FORMATS", "LOG_LEGEND", "RELAX_GTOL", "START_MAXITER", "STEP_GTOL",
           "Protocol", "RunSettings", "Segment", "StrainResult", "hold", "ramp", "read_frame",
           "readable_frames", "resume_strain", "run_strain", "start_frame", "step_frame"]
