"""Environments: the ``NavEnv`` protocol and its adapters (house, later habitat and mesh).

Adapters are imported by their own module only, so a missing simulator never breaks import.
"""

from himemvln.envs.base import NavEnv

__all__ = ["NavEnv"]
