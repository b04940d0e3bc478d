"""The paper's printed M, C, G (Kayacan et al. 2013, after eq. (sondenklem)).

Typed in from the paper on purpose: this module is the verification oracle for
`plant_model.derivation` and is used nowhere else.
"""

from __future__ import annotations

import numpy as np

__all__ = ["printed_M", "printed_C", "printed_G"]


def printed_M(q, p) -> np.ndarray:
    """M11, M12 = M21, M22 as printed; q = (theta, alpha), p a RobotParameters."""
    phi = q[1] - q[0]
    m11 = p.M_s * p.R**2 + p.m_p * p.R**2 + p.m_p * p.l**2 + p.I_s + p.I_p + 2 * p.m_p * p.R * p.l * np.cos(phi)
    m12 = -p.m_p * p.l**2 - p.I_p - p.m_p * p.R * p.l * np.cos(phi)
    m22 = p.m_p * p.l**2 + p.I_p
    return np.array([[m11, m12], [m12, m22]])


def printed_C(q, qd, p) -> np.ndarray:
    """C11 = m_p R l sin(alpha - theta)(alpha_dot - theta_dot)^2 + zeta theta_dot, C21 = zeta alpha_dot."""
    phi = q[1] - q[0]
    c11 = p.m_p * p.R * p.l * np.sin(phi) * (qd[1] - qd[0]) ** 2 + p.zeta * qd[0]
    c21 = p.zeta * qd[1]
    return np.array([c11, c21])


def printed_G(q, p) -> np.ndarray:
    """G11 = -G21 = -m_p g l sin(alpha - theta)."""
    g11 = -p.m_p * p.g * p.l * np.sin(q[1] - q[0])
    return np.array([g11, -g11])
