"""The trust radius after a trial step."""
import numpy as np


def next_radius(radius, norm, rho, boundary, failed=np.inf, max_radius=np.inf, memory=np.inf,
                relax=1.25):
    """The trust radius after a trial step of length ``norm`` (Å) with ratio ``rho`` (actual
    over predicted change): ¼ of the step below ρ = ¼, twice the radius for a boundary step
    above ρ = ¾ — but, after a rejected step (ρ ≤ 1e-4) of length ``failed``, at most
    ``memory`` (∞: plain doubling) of that length, which each step accepted at this cap
    relaxes by ``relax``.  (Without the memory, a floppy mode's radius cycled Δ, 2Δ, 4Δ
    rejected, Δ: a third of the steps of a 3D scene's settling were rejected.)
    Returns ``(radius, failed)``."""
    if rho < 0.25:
        return 0.25 * norm, (norm if rho <= 1e-4 else failed)
    if rho > 0.75 and boundary:
        grown = 2.0 * radius
        if np.isfinite(failed) and np.isfinite(memory):
            if radius >= 0.99 * memory * failed:
                failed *= relax
            grown = min(grown, max(radius, memory * failed))
        return min(grown, max_radius), failed
    return radius, failed
