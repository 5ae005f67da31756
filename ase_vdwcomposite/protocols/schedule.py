"""Strain protocols as data.

A :class:`Protocol` is a list of segments — :func:`ramp` to a strain over n steps,
:func:`hold` for n steps — a time step Δt (s) and a :class:`~.deformation.Deformation` (how the
protocol's scalar strain s becomes a deformation gradient F(s); default the paper's isochoric
uniaxial stretch λ = 1 + s).  :meth:`Protocol.paper` is the paper's: 50 % (λ = 1.5) in 20 steps,
hold 120, back to 0 in 20, hold 120, Δt = 1 s.
"""
import functools
import numbers
from dataclasses import dataclass, field

import numpy as np

from ..errors import plain
from .deformation import Deformation


def check_number(name, value, unit="", what="a number", *, minimum=0.0, inclusive=False,
                 whole=False, maximum=None):
    """``value`` as a float (int if ``whole``) if it is a finite number above ``minimum``
    (or equal to it, if ``inclusive``; below ``maximum`` if given) and whole if ``whole``;
    else ValueError naming ``name``, the value and its ``unit``, e.g. ``gtol must be a
    gradient norm > 0 eV/Å, got 0.0 eV/Å``."""
    u = f" {unit}" if unit else ""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if ok:
        v = float(value)
        ok = bool(np.isfinite(v) and (v >= minimum if inclusive else v > minimum)
                  and (maximum is None or v < maximum) and (not whole or v == int(v)))
    if not ok:
        bound = f"{'>=' if inclusive else '>'} {minimum:g}" + \
            (f" and < {maximum:g}" if maximum is not None else "")
        got = plain(value) + (u if isinstance(value, numbers.Real) and
                              not isinstance(value, bool) else "")
        raise ValueError(f"{name} must be {what} {bound}{u}, got {got}")
    return int(value) if whole else float(value)


# --- protocols ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Segment:
    """``steps`` time steps; a ramp to strain ``to`` (linear in the step index) or, with
    ``to=None``, a hold at the current strain."""
    steps: int
    to: float = None

    def __post_init__(self):
        if isinstance(self.steps, bool) or not isinstance(self.steps, numbers.Real) or \
                int(self.steps) != self.steps or self.steps < 1:
            raise ValueError(f"a segment needs a whole number of steps >= 1, got "
                             f"{plain(self.steps)}")
        object.__setattr__(self, "steps", int(self.steps))
        if self.to is not None:
            if not np.isfinite(float(self.to)):
                raise ValueError(f"a ramp needs a finite target strain, got {plain(self.to)}")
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


def _segment_strain(seg, start, k):
    """Strain after step ``k`` (1 … seg.steps) of segment ``seg`` that starts at ``start``."""
    return start if seg.to is None else start + (seg.to - start) * k / seg.steps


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
            raise ValueError(f"dt must be a positive time step in s, got {plain(self.dt)} s")
        object.__setattr__(self, "dt", dt)
        if not isinstance(self.deformation, Deformation):
            raise TypeError(f"deformation must be a Deformation, got "
                            f"{type(self.deformation).__name__}")

    def check(self, dim):
        """Raise ValueError, naming the step and its strain, unless every step's deformation
        gradient exists in ``dim`` dimensions (e.g. an isochoric stretch needs λ = 1 + s > 0);
        returns the protocol."""
        for k in range(self.nsteps + 1):
            try:
                f = self.gradient(k, dim)
            except ValueError as err:
                raise ValueError(f"protocol step {k} (strain {plain(self.strain(k))}, "
                                 f"{self.deformation.mode}): {err}") from None
            if not np.all(np.isfinite(f)) or not np.linalg.det(f) > 0:
                raise ValueError(f"protocol step {k} (strain {plain(self.strain(k))}, "
                                 f"{self.deformation.mode}): the deformation gradient is not "
                                 "invertible with a positive determinant")
        return self

    @classmethod
    def paper(cls, strain=0.5, dt=1.0, steps=(20, 120, 20, 120), deformation=None):
        """The paper's protocol: ramp to ``strain`` (50 %: λ = 1.5), hold, ramp back to 0,
        hold, with ``steps`` = (20, 120, 20, 120) and Δt = 1 s; isochoric uniaxial."""
        if len(tuple(steps)) != 4:
            raise ValueError(f"steps must be four step counts (ramp, hold, release, hold), got "
                             f"{tuple(steps)!r}")
        if not np.isfinite(float(strain)):
            raise ValueError(f"the peak strain must be finite, got {plain(strain)}")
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
                out.append(_segment_strain(seg, start, k))
        return np.array(out)

    def strains(self):
        """Strain after every step, (nsteps + 1,) with 0 at step 0."""
        return self._strains.copy()

    def strain(self, step):
        """Strain after ``step`` (:meth:`strains`' entry, computed from the segments alone: a
        step of a run reads its protocol back from the frame)."""
        if not 0 < step <= self.nsteps:
            return float(self._strains[step])
        start, first = 0.0, 1  # the strain where a segment starts; its first step
        for seg in self.segments:
            if step < first + seg.steps:
                return _segment_strain(seg, start, step - first + 1)
            if seg.steps:
                start = _segment_strain(seg, start, seg.steps)
            first += seg.steps
        return start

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
