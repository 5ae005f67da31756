"""Trust-region Newton with curved steps over rigid-body coordinates: the settings
(``options.py``), the trust-region subproblem (``subproblem.py``), the model (``model.py``),
contacts and their curved path (``contacts.py``), landings (``landing.py``), the trust radius
(``radius.py``) and the iteration (``trust_region.py``)."""
from .options import NewtonOptions
from .trust_region import NewtonTrustRegion, TrialStep

__all__ = ["NewtonOptions", "NewtonTrustRegion", "TrialStep"]
