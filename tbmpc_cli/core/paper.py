"""The paper's published values, in one place, with where they come from.

The paper: Tube-Based MPC of the AR.Drone 2.0's horizontal dynamics (OptiTrack,
ROS, τ = 0.05 s). Used by the report (its "paper" column), the tests (reference
numbers) and the benchmarks (the paper's system). docs/design.md §3 and §6.
"""

from __future__ import annotations

import numpy as np

#: §4, the identified model (2) with the bounds (12) α = β = 0.97
A = np.array([[1.0, 0.049, 0.0524], [0.0, 0.97, 0.4294], [0.0, 0.0, 0.9389]])
B = np.array([[0.005], [0.01], [0.0695]])
ALPHA = 0.97
BETA = 0.97
TAU = 0.05
#: §5.1, the design: K of law (6), the weights and horizon of QP (10)
K = np.array([[-0.5, -0.4, -1.0]])
Q = np.diag([0.8, 1.2, 1.0])
R = 5.0
N = 30
#: §5.1, the constraints X (position, speed, angle; lower and upper bounds) and U (|u| ≤ U_MAX)
X_LO = np.array([-0.6, -1.0, -0.3])
X_HI = np.array([1.8, 1.0, 0.3])
U_MAX = 0.56
#: §5.1, the printed X̄ (H = [I₃ I₃]ᵀ read as [I₃; −I₃], lower bounds last) and Ū
XBAR_LO = np.array([-0.1, -0.321, -0.094])
XBAR_HI = np.array([1.3, 0.321, 0.094])
UBAR = 0.332

#: derived, not printed: h_Z implied by X and the printed X̄ (bound − tightened bound), h_KZ by U and Ū
HZ_IMPLIED = np.array([0.5, 0.679, 0.206])
HKZ_IMPLIED = 0.228
#: computed independently for the printed X̄, Ū (Gilbert & Tan 1991): X̄f(0)'s determination index and rows
MOAS_INDEX = 28
MOAS_ROWS = 68
#: computed from A, B, K above: the eigenvalues of A_K = A + B K and P of A_Kᵀ P A_K − P + Q + Kᵀ R K = 0
AK_EIGENVALUES = np.array([0.93066, 0.95112 + 0.09605j, 0.95112 - 0.09605j])
P = np.array([[34.452, 13.561, 28.335], [13.561, 17.490, 40.902], [28.335, 40.902, 171.441]])
