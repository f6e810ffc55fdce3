"""Named slots of the small packed arrays the compiled kernels read.

The kernels take their gains, limits and nominal parameters as flat float64
arrays, and keep the inner loop's and the expert's state in fixed-width rows.
Each slot is named here once: the packer (``Gains.attitude_array``,
``world.limits_array``, ``control.expert.nominal_parameters``) writes by name
and the kernels read by name, so no reader restates an order. numba freezes
these module constants into the kernels at compile time (as it freezes
``_types`` and ``_obs_layout``), and the cache is keyed on this file
(``_compile.FROZEN_CONSTANTS``), so an edit here recompiles them.

A width (``N_...``) is the number of slots; a slot holding a 3-vector names its
first entry (axis k at ``slot + k``).
"""

from __future__ import annotations

# Attitude-loop gains, ``Gains.attitude_array()``: read by the step kernel
# (``world``) and, in thrust_torque mode, by the expert.
AG_A_P = 0  # a_p of (32)
AG_A_D = 1  # a_d of (32)
AG_BETA1 = 2  # β1 of (32)
AG_BETA2 = 3  # β2 = 2β1/(1 + β1)
AG_RHO1 = 4  # ρ1 of observer (30)
AG_RHO2 = 5  # ρ2 of observer (30)
AG_DERIVATIVE = 6  # the Φ_d differentiator's code (``laws.DERIVATIVE_SOURCES``)
AG_LIPSCHITZ = 7  # L of Levant's differentiator (rad/s³)
AG_BANDWIDTH = 8  # ω of the linear differentiator (rad/s)
AG_PSI_D = 9  # ψ_d of (26) (rad)
AG_OBSERVER = 10  # 1.0: (32) compensates d̂' of (30); 0.0: it does not
AG_TILT = 11  # the thrust cone's half-angle (rad; 0: none)
AG_PITCH = 12  # (26)'s pitch formula: ``laws.PITCH_FORMULAS`` code
N_ATT_GAINS = 13

# Position-loop gains, ``Gains.position_array()``: read by the expert.
PG_K_P = 0  # k_p of (23)
PG_K_D = 1  # k_d of (23)
PG_ALPHA1 = 2  # α1 of (23)
PG_ALPHA2 = 3  # α2 = 2α1/(1 + α1)
PG_LAMBDA1 = 4  # λ1 of observer (20)
PG_LAMBDA2 = 5  # λ2 of observer (20)
PG_OBSERVER = 6  # 1.0: (23) compensates δ̂ of (20); 0.0: it does not
PG_NORMALISE = 7  # 1.0: (23)'s weights a_ij, b_i divided by d_i + b_i; 0.0: as given
PG_LAYER = 8  # boundary layer of (20)'s sign, m/s (0.0: the printed sign)
N_POS_GAINS = 9

# Actuator limits, ``world.limits_array(scenario)``.
LIM_T_MIN = 0  # smallest thrust (N)
LIM_T_MAX = 1  # largest thrust (N)
LIM_TAU = 2  # largest |τ_k| (N m), 3
LIM_ENFORCE = 5  # 1.0: the plant saturates at the limits; 0.0: unlimited
N_LIMITS = 6

# Nominal parameters the expert knows, ``control.expert.nominal_parameters``.
NOM_MASS = 0  # m° (kg)
NOM_GRAVITY = 1  # g (m/s²)
NOM_J = 2  # J°1..J°3 (kg m²), 3
NOM_ARM = 5  # l° (m), roll and pitch
NOM_MOMENT = 6  # c° (m), yaw
N_NOMINAL = 7

# Inner-loop state per agent, ``WorldState.ctrl`` (B, n, CTRL_DIM).
IL_RATE_HAT = 0  # observer (30)'s ω̂ (rad/s), 3
IL_DHAT = 3  # observer (30)'s d̂' (rad/s²), 3
IL_DIFF = 6  # differentiator state of Φ_d, 3 values per axis (z0, z1, z2): 9
IL_READY = 15  # 0.0 until the first period has initialised the slots above
CTRL_DIM = 16

# Expert state per row, ``control.expert.ExpertCore`` (rows, EXPERT_STATE_DIM).
EX_VEL_HAT = 0  # observer (20)'s v̂ (m/s), 3
EX_DELTA_HAT = 3  # observer (20)'s δ̂ (m/s²), 3
EX_PREV_VEL = 6  # the velocity observed one period ago (m/s), 3
EX_RATE_HAT = 9  # observer (30)'s ω̂ (rad/s), 3, thrust_torque mode
EX_DHAT = 12  # observer (30)'s d̂' (rad/s²), 3, thrust_torque mode
EX_PREV_RATE = 15  # the rates observed one period ago (rad/s), 3
EX_DIFF = 18  # differentiator state of Φ_d, 3 per axis: 9
EX_READY = 27  # 0.0 until the first call has initialised the slots above
EXPERT_STATE_DIM = 28
