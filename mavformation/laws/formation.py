"""Per-link formation terms, summed per agent: eqs. (6)-(9) and (13)-(17).

Every topology of the paper is a set of directed links (seeker i -> sought j):
all-to-all (13) links i to every other member, ring (14) to both ring
neighbours, cyclic pursuit (15) and the chain (7)/(17), (6)/(16) to the agent
ahead. The bearings passed in are to the actual agent or to its virtual agent
(11)-(12); that choice is made by the caller, not here.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .geometry import Values, wrap_pi


def cosine_coupling_rps(beta_rad: ArrayLike, cos_beta0: Values, kappa: ArrayLike) -> np.ndarray:
    """Eqs. (7), (13)-(15), (17): per-link term -kappa (cos beta - cos beta0).

    (13) and (14) are the case cos beta0 = 0, (15) is cos beta0 = cos(pi/n).
    """
    terms: np.ndarray = -np.asarray(kappa) * (np.cos(beta_rad) - cos_beta0)
    return terms


def distance_coupling_rps(beta_rad: ArrayLike, distance_m: Values, separation_m: Values, kv: ArrayLike,
                          cv: ArrayLike) -> np.ndarray:
    """Eqs. (6), (16): -kv beta ln(((cv - 1) d + d_s) / (cv d_s))."""
    ratio = ((np.asarray(cv) - 1.0) * distance_m + separation_m) / (np.asarray(cv) * separation_m)
    terms: np.ndarray = -np.asarray(kv) * np.asarray(beta_rad) * np.log(ratio)
    return terms


def phase_coupling_rps(separation_rad: ArrayLike, setpoint_rad: Values, kappa: ArrayLike) -> np.ndarray:
    """Not in the paper: kappa sin(wrap(phi - phi_s)) on the angle at the target.

    The side-aware alternative to (7) for set-points where cos beta cannot tell
    the intended place from its mirror (see README, "Where the paper's law fails").
    Too large a gap (the agent behind) gives a positive, inward turn that speeds
    the agent up on its orbit, as (7) does near its own equilibrium.
    """
    terms: np.ndarray = np.asarray(kappa) * np.sin(wrap_pi(np.asarray(separation_rad) - setpoint_rad))
    return terms


def cyclic_cos_beta0(n_members: int) -> float:
    """Eq. (15): the set-point cos(pi/n) of balanced cyclic pursuit."""
    return float(np.cos(np.pi / n_members))


def beta0_from_distance_rad(separation_m: ArrayLike, orbit_m: ArrayLike) -> np.ndarray:
    """Eq. (8): beta0 = pi/2 - acos(d_s / (2 rho_d))."""
    beta0: np.ndarray = np.pi / 2 - np.arccos(np.asarray(separation_m) / (2.0 * np.asarray(orbit_m)))
    return beta0


def separation_angle_from_distance_rad(separation_m: ArrayLike, orbit_m: ArrayLike) -> np.ndarray:
    """Eq. (9), first branch: phi_s = 2 asin(d_s / (2 rho_d))."""
    phi: np.ndarray = 2.0 * np.arcsin(np.asarray(separation_m) / (2.0 * np.asarray(orbit_m)))
    return phi


def sum_per_agent(seeker_idx: np.ndarray, link_terms: np.ndarray, n_agents: int) -> np.ndarray:
    """Add link terms into their seekers' yaw rates (an agent may seek several).

    Terms per seed (S, L) of a batched run give (S, n); seekers shared (L,) or per seed
    (S, L), flat (seed s's agent k is s n + k, see geometry.at). Each seed's links go to
    bins of their own, in link order: every sum is added in the order of the single run.
    """
    if link_terms.ndim == 1:
        return np.bincount(seeker_idx, weights=link_terms, minlength=n_agents)
    seeds = link_terms.shape[0]
    flat = seeker_idx if seeker_idx.ndim == 2 else seeker_idx + n_agents * np.arange(seeds)[:, None]
    summed = np.bincount(flat.ravel(), weights=link_terms.ravel(), minlength=seeds * n_agents)
    return summed.reshape(seeds, n_agents)


def all_to_all_rps(x_m: np.ndarray, y_m: np.ndarray, heading_rad: np.ndarray, orbit_m: np.ndarray,
                   target_x_m: Values, target_y_m: Values, kappa: float, virtual: bool,
                   weight: np.ndarray | None = None, chunk: int = 512, at_own_range: bool = False) -> np.ndarray:
    """Eq. (13): -kappa sum_{j != i} cos(beta~_ij) for every member, summed densely.

    cos(beta_ij) = cos(gamma_ij) cos(theta_i) + sin(gamma_ij) sin(theta_i), with
    gamma_ij the direction from i to (virtual) j, so the sum needs only the sums of
    unit vectors. O(n^2) work in row chunks of ``chunk``: memory O(chunk n), no
    link list of n (n - 1) entries. ``weight`` (0/1 per j) drops stale neighbours.
    ``at_own_range`` (not in the paper; the standoff law's, with ``virtual``): j seen at i's own
    range along its bearing from the target, so the equilibrium is an angle at the target
    wherever i flies.
    Members may carry a leading seed axis (S, n), the target then (S, 1): a batched run.
    """
    n = x_m.shape[-1]
    theta = np.pi / 2 - heading_rad
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    out = np.empty(x_m.shape)
    rel_x, rel_y = x_m - target_x_m, y_m - target_y_m
    # j's offset from the target scaled by radius_i / radius_j: their ranges (at_own_range: j at
    # i's range) or their orbits (eq. (11): j on i's orbit)
    radius = np.maximum(np.hypot(rel_x, rel_y), 1e-9) if at_own_range else orbit_m if virtual else None
    for a in range(0, n, chunk):
        b = min(a + chunk, n)
        if radius is not None:
            scale = radius[..., a:b, None] / radius[..., None, :]
            dx = scale * rel_x[..., None, :] - rel_x[..., a:b, None]
            dy = scale * rel_y[..., None, :] - rel_y[..., a:b, None]
        else:
            dx = rel_x[..., None, :] - rel_x[..., a:b, None]
            dy = rel_y[..., None, :] - rel_y[..., a:b, None]
        d = np.hypot(dx, dy)
        d[..., np.arange(b - a), np.arange(a, b)] = np.inf  # no self term
        inv = 1.0 / np.maximum(d, 1e-9)
        if weight is not None:
            inv *= weight[..., None, :]
        out[..., a:b] = cos_t[..., a:b] * (dx * inv).sum(axis=-1) + sin_t[..., a:b] * (dy * inv).sum(axis=-1)
    return -kappa * out
