"""Strain protocols as data.

A :class:`Protocol` is a list of segments — :func:`ramp` to a strain over n steps,
:func:`hold` for n steps — a time step Δt (s) and a :class:`~.deformation.Deformation` (how the
protocol's scalar strain s becomes a deformation gradient F(s); default the paper's isochoric
uniaxial stretch λ = 1 + s).  :meth:`Protocol.paper` is the paper's: 50 % (λ = 1.5) in 20 steps,
hold 120, back to 0 in 20, hold 120, Δt = 1 s.
"""
import functools
from dataclasses import dataclass, field

import numpy as np

from .deformation import Deformation


# --- protocols ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Segment:
    """``steps`` time steps; a ramp to strain ``to`` (linear in the step index) or, with
    ``to=None``, a hold at the current strain."""
    steps: int
    to: float = None

    def __post_init__(self):
        if int(self.steps) != self.steps or self.steps < 1:
            raise ValueError(f"a segment needs a whole number of steps >= 1, got {self.steps!r}")
        object.__setattr__(self, "steps", int(self.steps))
        if self.to is not None:
            object.__setattr__(self, "to", float(self.to))

    @property
    def kind(self):
        return "hold" if self.to is None else "ramp"


def ramp(to, steps):
    """Ramp from the current strain to ``to`` in ``steps`` equal increments."""
    return Segment(steps, to)


def hold(steps):
    """Hold the current strain for ``steps`` steps."""
    return Segment(steps, None)


@dataclass(frozen=True)
class Protocol:
    """Segments, time step ``dt`` (s) and the deformation mode.

    Step k (1 … :attr:`nsteps`) ends at time k·dt with strain :meth:`strain` (k); the strain
    starts at 0.
    """
    segments: tuple
    dt: float = 1.0
    deformation: Deformation = field(default_factory=Deformation)

    def __post_init__(self):
        segs = tuple(self.segments)
        if not segs or not all(isinstance(s, Segment) for s in segs):
            raise ValueError("a protocol needs at least one Segment (ramp(...) or hold(...))")
        object.__setattr__(self, "segments", segs)
        dt = float(self.dt)
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive time step in s, got {self.dt!r}")
        object.__setattr__(self, "dt", dt)

    @classmethod
    def paper(cls, strain=0.5, dt=1.0, steps=(20, 120, 20, 120), deformation=None):
        """The paper's protocol: ramp to ``strain`` (50 %: λ = 1.5), hold, ramp back to 0,
        hold, with ``steps`` = (20, 120, 20, 120) and Δt = 1 s; isochoric uniaxial."""
        a, b, c, d = steps
        return cls((ramp(strain, a), hold(b), ramp(0.0, c), hold(d)), dt,
                   deformation or Deformation())

    @classmethod
    def parse(cls, text, dt=1.0, deformation=None):
        """From ``"paper"`` or a spec like ``"ramp:0.5:20,hold:120,ramp:0:20,hold:120"``."""
        if text == "paper":
            return cls.paper(dt=dt, deformation=deformation)
        segs = []
        for part in text.split(","):
            bits = part.strip().split(":")
            try:
                if bits[0] == "ramp" and len(bits) == 3:
                    segs.append(ramp(float(bits[1]), int(bits[2])))
                elif bits[0] == "hold" and len(bits) == 2:
                    segs.append(hold(int(bits[1])))
                else:
                    raise ValueError
            except ValueError:
                raise ValueError(f"protocol segment {part!r}: expected ramp:STRAIN:STEPS or "
                                 "hold:STEPS") from None
        return cls(tuple(segs), dt, deformation or Deformation())

    @property
    def nsteps(self):
        return sum(s.steps for s in self.segments)

    @functools.cached_property
    def _strains(self):
        out = [0.0]
        for seg in self.segments:
            start = out[-1]
            for k in range(1, seg.steps + 1):
                out.append(start if seg.to is None else start + (seg.to - start) * k / seg.steps)
        return np.array(out)

    def strains(self):
        """Strain after every step, (nsteps + 1,) with 0 at step 0."""
        return self._strains.copy()

    def strain(self, step):
        return float(self._strains[step])

    def time(self, step):
        """t_k = k Δt, s."""
        return step * self.dt

    def gradient(self, step, dim):
        """F (dim × dim) at the end of ``step``."""
        return self.deformation.gradient(self.strain(step), dim)

    def todict(self):
        return dict(segments=[[s.steps, s.to] for s in self.segments], dt=self.dt,
                    deformation=self.deformation.todict())

    @classmethod
    def fromdict(cls, d):
        return cls(tuple(Segment(int(n), to) for n, to in d["segments"]), d["dt"],
                   Deformation.fromdict(d["deformation"]))

    def __str__(self):
        segs = ", ".join(f"ramp to {s.to:g} in {s.steps}" if s.to is not None
                         else f"hold {s.steps}" for s in self.segments)
        return f"{segs} (Δt = {self.dt:g} s, {self.deformation.mode})"
