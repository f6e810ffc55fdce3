"""The observation's positional layout, named once.

Every offset below is derived from one table of (part, width), ``FIXED``: the
writer kernel (``observation._observe``), the reader kernel (the expert,
``control/expert._expert_kernel``), ``observation.ObsLayout`` (its slices, the
sensor noise per entry) and ``learn.error_indices`` all read these names, and
numba freezes them into the kernels at compile time. A new fixed part is one
row of ``FIXED`` (and the kernel line that writes it); everything after it
moves with it.

Layout of one agent's observation (see ``observation`` for what each part holds)::

    FIXED parts | previous_action (A) | K neighbour slots of SLOT | absolute (9)? | ages?
"""

from __future__ import annotations

#: The fixed parts at the start of every observation, in order: (name, width).
FIXED: tuple[tuple[str, int], ...] = (
    ("own_velocity", 3),
    ("own_attitude", 3),
    ("own_rates", 3),
    ("realised_control", 3),
    ("reference_accel", 3),
    ("leader_weight", 1),
    ("leader_error", 3),
    ("leader_velocity", 3),
)


def _offsets() -> dict[str, int]:
    out, start = {}, 0
    for name, width in FIXED:
        out[name] = start
        start += width
    out["previous_action"] = start
    return out


_AT = _offsets()
OWN_VELOCITY = _AT["own_velocity"]
OWN_ATTITUDE = _AT["own_attitude"]
OWN_RATES = _AT["own_rates"]
REALISED_CONTROL = _AT["realised_control"]
REFERENCE_ACCEL = _AT["reference_accel"]
LEADER_WEIGHT = _AT["leader_weight"]
LEADER_ERROR = _AT["leader_error"]
LEADER_VELOCITY = _AT["leader_velocity"]
#: Where the previous action starts: the end of the fixed parts.
PREVIOUS_ACTION = _AT["previous_action"]

#: One neighbour slot: (name, width), and the offsets within a slot.
SLOT_PARTS: tuple[tuple[str, int], ...] = (
    ("mask", 1),
    ("weight", 1),
    ("position_error", 3),
    ("velocity_error", 3),
)
SLOT_MASK = 0
SLOT_WEIGHT = SLOT_MASK + 1
SLOT_POSITION = SLOT_WEIGHT + 1
SLOT_VELOCITY = SLOT_POSITION + 3
SLOT = SLOT_VELOCITY + 3

#: The optional absolute part: p_i, χ_d, χ̇_d.
ABSOLUTE = 9

assert sum(w for _, w in SLOT_PARTS) == SLOT
