"""Array aliases and frame conventions shared by every layer.

Frames and units
----------------
* World frame: inertial, z up, metres. Gravity acts along -z with magnitude ``g``.
* Euler angles ``(phi, theta, psi)`` (roll, pitch, yaw, rad) as in the paper's (2):
  the thrust direction is
  ``(cφ sθ cψ + sφ sψ, cφ sθ sψ − sφ cψ, cφ cθ)``.
* Attitude dynamics follow the paper's (3) on the Euler angles directly
  (``J φ̈ = l τ1 + d``), not on body rates.

Shapes
------
``B`` is the batch (number of envs), ``n`` the number of agents. Vectors are
``(..., n, 3)``. Physics is float64; observations and actions handed to learners
are float32.

Per-agent state vector (length ``STATE_DIM = 12``), in this order::

    [p (3), v (3), Φ (3), Φ̇ (3)]
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

STATE_DIM = 12
POS = slice(0, 3)
VEL = slice(3, 6)
ATT = slice(6, 9)
RATE = slice(9, 12)

# Columns of the per-agent physical parameter table ``params`` (B, n, N_PARAMS).
P_MASS = 0  # true mass m (kg)
P_MASS_NOM = 1  # nominal mass m° known to controllers (kg)
P_J = 2  # true inertia J1..J3 (kg m²): columns 2, 3, 4
P_J_NOM = 5  # nominal inertia J°1..J°3 (kg m²): columns 5, 6, 7
P_ARM = 8  # true arm length l (m)
P_ARM_NOM = 9  # nominal arm length (m)
P_MOMENT = 10  # true force-to-moment factor c (m)
P_MOMENT_NOM = 11  # nominal force-to-moment factor (m)
P_THRUST_CAP = 12  # true largest thrust (N): inf, or a failed motor's cap ([[failures]])
N_PARAMS = 13
