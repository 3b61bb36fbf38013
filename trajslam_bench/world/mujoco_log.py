"""MuJoCo's warnings go to Python's :mod:`logging`, not to ``MUJOCO_LOG.TXT``.

Left alone, MuJoCo appends each simulation warning (``Nan, Inf or huge value in QVEL``,
contact buffer full, ...) to ``MUJOCO_LOG.TXT`` in the current directory and prints it. The
:class:`~trajslam_bench.world.World` already turns those warnings into a
:class:`~trajslam_bench.world.PhysicsError`; the message text is logged as a warning of the
``trajslam_bench.mujoco`` logger, so it shows where the application's logging sends it (on
stderr by default, in the captured log under pytest) and no file appears where the suite
runs.

The handler is installed when :mod:`trajslam_bench.world` is imported, and only if no other
warning handler is installed (dm_control, for one, installs its own; a handler installed
later replaces this one). ``mujoco.set_mju_user_warning(None)`` restores MuJoCo's default.
"""

from __future__ import annotations

import logging

import mujoco

__all__ = ["LOGGER", "route_mujoco_warnings"]

LOGGER = logging.getLogger("trajslam_bench.mujoco")
"""The logger MuJoCo's warnings are sent to."""


def _log_warning(message: str) -> None:
    LOGGER.warning("MuJoCo: %s", message)


def route_mujoco_warnings() -> bool:
    """Send MuJoCo's warnings to :data:`LOGGER` unless another handler is installed.

    Returns:
        whether this call installed the handler.
    """
    if mujoco.get_mju_user_warning() is not None:
        return False
    mujoco.set_mju_user_warning(_log_warning)
    return True
