"""Pure pair math (numba kernels): the Everaers potential (:class:`Everaers`), its cutoff
(:class:`Cutoff`) and the Prony series of the bonds' relaxation modulus (:class:`Prony`)."""
from .cutoff import Cutoff
from .everaers import Everaers
from .prony import Prony

__all__ = ["Cutoff", "Everaers", "Prony"]
