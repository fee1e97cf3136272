"""Pairwise classification of Definitions 4–7, as telemetry.

For a pair (i, j) with r_ji = r_i − r_j, η the actual headings and u the
speeds, (22) splits d/dt c_ij into I = 2 u_i r_jiᵀη_i and J = −2 u_j r_jiᵀη_j.
Signs of the projections (as the paper states them) decide who contributes.
"""

from __future__ import annotations

import math

FULLY_COOPERATIVE = "fully_cooperative"  # Definition 4
SEMI_BY_I = "semi_cooperative"  # Definitions 5 and 6 with I + J ≥ 0 (by i or by j)
COLLISION_COURSE = "collision_course"  # Definition 7, or 5/6 with I + J < 0
KINDS = (FULLY_COOPERATIVE, SEMI_BY_I, COLLISION_COURSE)


def classify_pair(xi: float, yi: float, thi: float, ui: float,
                  xj: float, yj: float, thj: float, uj: float) -> str:
    """Which of Definitions 4–7 the pair's current motion falls under."""
    rx = xi - xj
    ry = yi - yj
    pi = rx * math.cos(thi) + ry * math.sin(thi)  # r_jiᵀ η_i
    pj = rx * math.cos(thj) + ry * math.sin(thj)  # r_jiᵀ η_j
    big_i = 2.0 * ui * pi
    big_j = -2.0 * uj * pj
    if pi >= 0.0 and pj <= 0.0:
        return FULLY_COOPERATIVE
    if pi < 0.0 and pj > 0.0:
        return COLLISION_COURSE
    return SEMI_BY_I if big_i + big_j >= 0.0 else COLLISION_COURSE
