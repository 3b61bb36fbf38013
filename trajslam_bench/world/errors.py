"""Errors raised by the world layer."""

from __future__ import annotations

__all__ = ["ArenaError", "PhysicsError"]


class ArenaError(ValueError):
    """An arena or scenario cannot be built or loaded (bad name, bad file, no valid spawn)."""


class PhysicsError(RuntimeError):
    """The simulation left its valid regime (NaN state, MuJoCo warnings, robot tipped over)."""
