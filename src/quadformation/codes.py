"""Crash codes: why an episode terminated, as an int that every adapter reports.

``infos[...]["crash_code"]`` holds one of these codes on every step from
``reset`` on (0 while nothing has crashed), so the info dicts keep the same
numeric keys throughout an episode. The name of a code::

    >>> from quadformation import CrashCode, CRASH_REASONS
    >>> CrashCode(3).reason, CRASH_REASONS[3]
    ('out_of_bounds', 'out_of_bounds')

Codes 1 to 4 are set by the compiled crash check of ``world.assess``, code 5 by
the collision check of ``task.termination``; a code is never reused for
another meaning.
"""

from __future__ import annotations

from enum import IntEnum


class CrashCode(IntEnum):
    """Why an episode terminated (0: it did not)."""

    NONE = 0  # no crash
    NON_FINITE = 1  # a state entry became NaN or infinite
    TILT = 2  # a thrust axis tilted beyond ``termination.tilt_limit_deg``
    OUT_OF_BOUNDS = 3  # an agent farther than ``termination.bound_radius`` from χ_d
    GROUND = 4  # an agent below ``termination.ground_height``
    COLLISION = 5  # two agents closer than ``termination.collision_radius``

    @property
    def reason(self) -> str:
        """The reason's name as results files store it: ``""`` for NONE, else e.g. ``"tilt"``."""
        return "" if self is CrashCode.NONE else self.name.lower()


#: ``CRASH_REASONS[code]`` is the reason's name (``""`` for code 0).
CRASH_REASONS: tuple[str, ...] = tuple(c.reason for c in CrashCode)


def crash_reason(code: int) -> str:
    """The name of a crash code (``""`` for 0); ValueError for a code that does not exist."""
    try:
        return CrashCode(int(code)).reason
    except ValueError:
        raise ValueError(
            f"crash code {code!r} does not exist; codes are {[int(c) for c in CrashCode]}"
        ) from None


__all__ = ["CRASH_REASONS", "CrashCode", "crash_reason"]
