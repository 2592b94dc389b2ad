"""Environments: the ``NavEnv`` protocol and its adapters (house, habitat, mesh), and the
shared pieces they are built from (``raycast``, ``grid``, ``recording``, ``checker``).

Adapters are imported by their own module only, so a missing simulator never breaks import.
"""

from himemvln.envs.base import NavEnv

__all__ = ["NavEnv"]
