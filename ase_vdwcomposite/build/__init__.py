"""Builders: configurations of rigid aggregates as ``ase.Atoms``."""
from .simple import random_composite, random_walk_aggregate

__all__ = ["random_composite", "random_walk_aggregate"]
