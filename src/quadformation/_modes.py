"""The world's command modes, named once.

How the world applies a period's command (``world`` explains each):
``"acceleration"`` (the virtual control u of (10), realised through (26) and
the attitude loop), ``"acceleration_ideal"`` (the thrust vector of (26)
realised exactly) and ``"thrust_torque"`` ((T, τ) applied directly). The kernels
compare the integer codes, which numba freezes at compile time (the cache is
keyed on this file, ``_compile.FROZEN_CONSTANTS``). Adding a mode touches every
function ``world``'s module docstring lists.
"""

from __future__ import annotations

from enum import IntEnum


class Mode(IntEnum):
    """A command mode of the world; ``Mode.name.lower()`` is its name in ``MODES``."""

    ACCELERATION = 0
    ACCELERATION_IDEAL = 1
    THRUST_TORQUE = 2


MODE_ACCEL = int(Mode.ACCELERATION)
MODE_ACCEL_IDEAL = int(Mode.ACCELERATION_IDEAL)
MODE_THRUST_TORQUE = int(Mode.THRUST_TORQUE)
#: The mode names the world takes, to their codes.
MODES = {m.name.lower(): int(m) for m in Mode}
#: Entries of one agent's command per mode: u (3), or (T, τ1, τ2, τ3).
COMMAND_DIM = {MODE_ACCEL: 3, MODE_ACCEL_IDEAL: 3, MODE_THRUST_TORQUE: 4}
