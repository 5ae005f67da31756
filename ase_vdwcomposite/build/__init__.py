"""Builders: configurations of rigid aggregates as ``ase.Atoms``.

:func:`composite` is the paper's recipe (DLA aggregates placed by random sequential adsorption,
compressed by :func:`compress` where RSA jams);
``simple.random_composite`` places random-walk clusters, for tests and benchmarks.
"""
from .composite import composite
from .compress import compress
from .dla import dla_aggregate, fractal_dimension, fractal_fit
from .rsa import PlacementError, cell_for_fraction, place, random_rotation
from .simple import random_composite, random_walk_aggregate

__all__ = ["composite", "compress", "dla_aggregate", "fractal_dimension", "fractal_fit",
           "PlacementError", "cell_for_fraction", "place", "random_rotation",
           "random_composite", "random_walk_aggregate"]
