"""The lunar landers' shared constants and model units (SSC, RWSC, TVR; ERRATA.md).

The authors solve these problems in non-dimensional units: length 1,000 m, speed 100 m/s and mass
10,000 kg, hence time 10 s, acceleration 10 m/s² and force 100,000 N. The model functions use the
non-dimensional constants below; ``STATE_SCALES`` maps them back to SI (``LandingModel``).
"""
from __future__ import annotations

# model units
LENGTH_M = 1000.0  # m per model unit of length
SPEED_M_S = 100.0  # m/s per model unit of speed
MASS_KG = 10000.0  # kg per model unit of mass
TIME_S = LENGTH_M / SPEED_M_S  # 10 s per model unit of time
ACCELERATION_M_S2 = SPEED_M_S / TIME_S  # 10 m/s^2
FORCE_N = MASS_KG * ACCELERATION_M_S2  # 100,000 N

# physical constants, SI
GRAVITY_M_S2 = 1.6229  # Moon
C1_N = 44000.0  # maximum thrust, all three landers (the paper's TVR "20 N" is a copying error)
ISP_S = 311.0
G0_M_S2 = 9.81
C2_M_S = ISP_S * G0_M_S2  # effective exhaust speed

# the same, non-dimensional (what the model functions use)
GRAVITY = GRAVITY_M_S2 / ACCELERATION_M_S2  # 0.16229
C1 = C1_N / FORCE_N  # 0.44
C2 = C2_M_S / SPEED_M_S  # 30.5091
U1_MAX = 1.0

# the parameters every lander records (``LandingModel.parameters``); each model adds its own
LANDER_PARAMETERS = {'gravity_m_s2': GRAVITY_M_S2, 'c1_N': C1_N, 'isp_s': ISP_S, 'g0_m_s2': G0_M_S2,
                     'c2_m_s': C2_M_S, 'gamma1': 1.0, 'length_scale_m': LENGTH_M, 'speed_scale_m_s': SPEED_M_S,
                     'mass_scale_kg': MASS_KG, 'gravity_nondim': GRAVITY, 'c1_nondim': C1, 'c2_nondim': C2}
