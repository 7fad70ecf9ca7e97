"""Not in the paper: a yaw-rate safety filter on the sum (19), and altitude bands.

Unicycles at constant speed, x' = V sin(psi), y' = V cos(psi), psi' = u (compass
headings, u positive to the right). For a pair (i, j) with r = p_j - p_i and
h = |r|^2 - d_min^2, h' = 2 r.v has no u in it (relative degree 2), and

    h'' = 2 |v|^2 + 2 V_j u_j (r . n_j) - 2 V_i u_i (r . n_i),   n(psi) = (cos psi, -sin psi)

(n is the heading's derivative, the unit vector to the right). The filter keeps
h'' + 2 a h' + a^2 h >= 0 (a second-order barrier with both roots at -a: h stays
positive when it starts so) for every close pair, by projecting the nominal yaw
rates onto these half-planes and each vehicle's box |u| <= g tan(phi_max) / V
(Hildreth's dual coordinate ascent: the least-squares change, exact when feasible).
See docs/separation.md.
"""
from __future__ import annotations

import numpy as np

HEAD_ON_GRADIENT = 0.02  # |r.n| / |r| below this for both: the barrier has no authority (see pair_constraints)
SWEEPS_MAX = 60          # Hildreth sweeps; it stops earlier once every row holds to 1e-9


def altitude_bands(altitude_m: np.ndarray, vertical_separation_m: float | None) -> np.ndarray:
    """Altitude layering: band index per agent, bands chained by gaps <= vertical_separation_m.

    Agents sorted by altitude start a new band where the gap to the one below exceeds the
    separation, so two agents in different bands are always more than that apart
    vertically. None: layering off, every agent in band 0.
    """
    n = len(altitude_m)
    if vertical_separation_m is None or n == 0:
        return np.zeros(n, dtype=np.intp)
    order = np.argsort(altitude_m, kind="stable")
    starts = np.concatenate(([0], (np.diff(altitude_m[order]) > vertical_separation_m).astype(np.intp)))
    bands = np.empty(n, dtype=np.intp)
    bands[order] = np.cumsum(starts)
    return bands


def pair_constraints(i: np.ndarray, j: np.ndarray, x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray,
                     speed_mps: np.ndarray, d_min_m: float,
                     rate_ps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Second-order barrier on h = d^2 - d_min^2: rows a_i u_i + a_j u_j >= b, one per pair.

    a_i = -2 V_i r.n_i, a_j = 2 V_j r.n_j, b = -2|v|^2 - 2 a h' - a^2 h (a = rate_ps).
    Where both gradients vanish (head-on, r along both headings) no yaw rate moves h''
    at once; the rows then ask both to turn right (rules of the air), which gives the
    barrier authority an instant later.
    """
    rx, ry = x_m[j] - x_m[i], y_m[j] - y_m[i]
    si, ci, sj, cj = np.sin(heading_rad[i]), np.cos(heading_rad[i]), np.sin(heading_rad[j]), np.cos(heading_rad[j])
    vi, vj = speed_mps[i], speed_mps[j]
    vx, vy = vj * sj - vi * si, vj * cj - vi * ci
    r_dot_ni, r_dot_nj = rx * ci - ry * si, rx * cj - ry * sj
    d = np.maximum(np.hypot(rx, ry), 1e-6)
    h = rx * rx + ry * ry - d_min_m * d_min_m
    h_dot = 2.0 * (rx * vx + ry * vy)
    b = -2.0 * (vx * vx + vy * vy) - 2.0 * rate_ps * h_dot - rate_ps * rate_ps * h
    a_i, a_j = -2.0 * vi * r_dot_ni, 2.0 * vj * r_dot_nj
    flat = (np.abs(r_dot_ni) < HEAD_ON_GRADIENT * d) & (np.abs(r_dot_nj) < HEAD_ON_GRADIENT * d)
    floor_i, floor_j = 2.0 * vi * d * HEAD_ON_GRADIENT, 2.0 * vj * d * HEAD_ON_GRADIENT
    a_i = np.where(flat, np.maximum(a_i, floor_i), a_i)
    a_j = np.where(flat, np.maximum(a_j, floor_j), a_j)
    return a_i, a_j, b


def project_yaw_rates_rps(nominal_rps: np.ndarray, i: np.ndarray, j: np.ndarray, a_i: np.ndarray,
                          a_j: np.ndarray, b: np.ndarray, max_rps: np.ndarray) -> np.ndarray:
    """argmin |u - u_nom|^2 s.t. a_i u_i + a_j u_j >= b per pair and |u| <= max_rps (Hildreth).

    Dual coordinate ascent, u = u_nom + G^T lambda, lambda >= 0, rows visited in order:
    deterministic, and the exact projection when the rows and boxes can all hold.
    When they cannot, the result is clipped to the box (the limit is the aircraft's).
    """
    u = nominal_rps.astype(np.float64)  # a copy (numba compiles this too: compiled.py)
    if len(i) == 0:
        return u
    lam = np.zeros(len(i))
    norm2 = np.maximum(a_i * a_i + a_j * a_j, 1e-12)
    involved = np.nonzero(np.bincount(np.concatenate((i, j)), minlength=len(u)))[0]  # np.unique, without a sort
    hi = max_rps[involved]
    lam_hi, lam_lo = np.zeros(len(involved)), np.zeros(len(involved))
    for _ in range(SWEEPS_MAX):
        worst = 0.0
        for r in range(len(i)):
            slack = a_i[r] * u[i[r]] + a_j[r] * u[j[r]] - b[r]
            worst = max(worst, -slack)
            step = max(-lam[r], -slack / norm2[r])
            lam[r] += step
            u[i[r]] += step * a_i[r]
            u[j[r]] += step * a_j[r]
        for q in range(len(involved)):  # the boxes, one agent at a time (a few: cheaper than arrays)
            k, uq = involved[q], u[involved[q]]
            worst = max(worst, abs(uq) - hi[q])
            d_hi = max(-lam_hi[q], uq - hi[q])  # row -u >= -hi
            lam_hi[q] += d_hi
            uq = uq - d_hi
            d_lo = max(-lam_lo[q], -hi[q] - uq)  # row u >= -hi
            lam_lo[q] += d_lo
            u[k] = uq + d_lo
        if worst <= 1e-9:
            break
    clipped: np.ndarray = np.clip(u, -max_rps, max_rps)
    return clipped


def safety_filter_rps(nominal_rps: np.ndarray, i: np.ndarray, j: np.ndarray, x_m: np.ndarray, y_m: np.ndarray,
                      heading_rad: np.ndarray, speed_mps: np.ndarray, d_min_m: float, rate_ps: float,
                      max_rps: np.ndarray) -> np.ndarray:
    """The safety filter: the nominal (19) projected onto every pair's barrier row (i < j pairs)."""
    a_i, a_j, b = pair_constraints(i, j, x_m, y_m, heading_rad, speed_mps, d_min_m, rate_ps)
    return project_yaw_rates_rps(nominal_rps, i, j, a_i, a_j, b, max_rps)
