"""Artificial potential fields of the economic MPCs (4.5)-(4.10), (4.82)-(4.83), with gradients.

The attractive potential pulls the collision-free trajectory xi^goal to the desired one xi^tr (4.5),
the repulsive potential pushes the robot away from each obstacle l closer than its safe distance
d_l^* (4.7):

    U_att = 1/2 kappa |xi^goal - xi^tr|^2                                               (4.5)
    U_rep = sum_l U_rep_l,  U_rep_l = 1/2 lambda (1/d_l(xi) - 1/d_l^*)^2 if d_l(xi) <= d_l^*, else 0   (4.7)

with d_l(xi) the signed distance from xi to the surface of obstacle l (negative inside; for the
thesis's spheres |xi - xi_l^obs| - r_l). The economic stage cost (4.9)/(4.82) is
kappa |xi^goal - xi^tr|^2 + sum_l chi_l lambda (1/d_l - 1/d_l^*)^2 = 2 (U_att + U_rep): the printed
norms carry no 1/2. chi_l of (4.10)/(4.83) switches obstacle l on when the reference
xi^tr_{k + c N_p}, c N_p steps ahead, is within d_l^* of it (`obstacle_switch`).

Every function takes the obstacle list as an argument (no globals) and works on numpy arrays
(points (3,) or (n, 3); planar points (2,) or (n, 2)) and, for spheres and vertical cylinders, on
CasADi symbols (SX/MX column vectors of 3 or 2 entries), so that the same formulas serve the
whole-body EMPC (3-D, `controllers.economic.empc`) and the planar REMPC (x-y only: pass 2-D points; an
obstacle is then cut by the plane, a sphere being the disc of its radius, a cylinder or prism its
footprint).

Decisions:
- Inside an obstacle (d <= 0) 1/d is undefined; the potentials use d_eff = max(d, d_floor) with
  d_floor = 1e-3 m, so the field stays finite and keeps pushing outwards. The hard no-fly
  constraints (4.19)-(4.20), not the potential, keep the robot out.
- Gauss-Newton form: U_rep_l = 1/2 lambda r_l^2 with the residual r_l = (1/d_eff - 1/d^*) for
  d <= d^* and 0 beyond; `repulsive_residuals` returns r and its Jacobian, which is what a
  sequential-QP solver needs (`controllers.economic.empc`).
- Prisms (geofence polygons) have a numpy distance only; their gradient is by central differences.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

D_FLOOR = 1e-3  # [m] distance floor of the repulsive potential (see module docstring)


# ---------------------------------------------------------------- distances
def _is_casadi(p) -> bool:
    try:
        import casadi as ca
    except ImportError:  # pragma: no cover - casadi is a dependency
        return False
    return isinstance(p, (ca.SX, ca.MX, ca.DM))


def _as_points(p) -> tuple[np.ndarray, bool]:
    arr = np.asarray(p, dtype=float)
    single = arr.ndim == 1
    return arr.reshape(-1, arr.shape[-1]), single


def signed_distance(p, obstacle):
    """Signed distance [m] from p to the obstacle's surface (negative inside).

    p: numpy (3,)/(n, 3) or (2,)/(n, 2) (planar: the obstacle's cut by the plane), or a CasADi
    column of 3 or 2 entries (spheres and cylinders only). Returns a float, an (n,) array or a
    CasADi scalar.
    """
    if _is_casadi(p):
        return _casadi_distance(p, obstacle)
    pts, single = _as_points(p)
    if pts.shape[1] == 3:
        d = np.atleast_1d(obstacle.distance(pts))
    elif pts.shape[1] == 2:
        d = _planar_distance(pts, obstacle)
    else:
        raise ValueError(f"points must have 2 or 3 coordinates, got {pts.shape[1]}")
    return float(d[0]) if single else d


def _planar_distance(xy: np.ndarray, obstacle) -> np.ndarray:
    from missions.obstacles import polygon_signed_distance

    if obstacle.kind == "sphere":
        return np.linalg.norm(xy - obstacle.centre[:2], axis=1) - obstacle.radius
    if obstacle.kind == "cylinder":
        return np.linalg.norm(xy - obstacle.centre_xy, axis=1) - obstacle.radius
    if obstacle.kind == "prism":
        return polygon_signed_distance(xy, obstacle.vertices_xy)
    raise ValueError(f"unknown obstacle kind {obstacle.kind!r}")


def _casadi_distance(p, obstacle):
    import casadi as ca

    n = p.shape[0]
    if obstacle.kind == "sphere":
        c = ca.DM(np.asarray(obstacle.centre, dtype=float)[:n])
        return ca.norm_2(p - c) - obstacle.radius
    if obstacle.kind == "cylinder":
        d_xy = ca.norm_2(p[:2] - ca.DM(np.asarray(obstacle.centre_xy, dtype=float))) - obstacle.radius
        if n == 2 or (np.isinf(obstacle.z_min) and np.isinf(obstacle.z_max)):
            return d_xy
        z = p[2]
        d_z = (
            ca.fmax(obstacle.z_min - z, z - obstacle.z_max)
            if np.isfinite(obstacle.z_min) and np.isfinite(obstacle.z_max)
            else (obstacle.z_min - z if np.isfinite(obstacle.z_min) else z - obstacle.z_max)
        )
        outside = ca.sqrt(ca.fmax(d_xy, 0) ** 2 + ca.fmax(d_z, 0) ** 2)
        return ca.fmin(ca.fmax(d_xy, d_z), 0) + outside
    raise ValueError(f"obstacle kind {obstacle.kind!r} has no CasADi distance (use numpy points)")


def distance_gradient(p: np.ndarray, obstacle, h: float = 1e-6) -> np.ndarray:
    """Gradient of `signed_distance` with respect to p (numpy; same shape as p).

    Spheres and cylinders analytically (the unit vector from the closest surface point; any unit
    vector at the centre or on the axis), prisms by central differences of step h [m].
    """
    pts, single = _as_points(p)
    dim = pts.shape[1]
    if obstacle.kind == "sphere":
        rel = pts - np.asarray(obstacle.centre, dtype=float)[:dim]
        g = _unit(rel)
    elif obstacle.kind == "cylinder":
        rel = pts[:, :2] - np.asarray(obstacle.centre_xy, dtype=float)
        g_xy = _unit(rel)
        if dim == 2:
            g = g_xy
        else:
            g = _cylinder_gradient(pts, obstacle, g_xy)
    else:
        g = np.empty_like(pts)
        for j in range(dim):
            e = np.zeros(dim)
            e[j] = h
            g[:, j] = (signed_distance(pts + e, obstacle) - signed_distance(pts - e, obstacle)) / (2 * h)
    return g[0] if single else g


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    out = np.zeros_like(v)
    out[:, 0] = 1.0  # any unit vector where the direction is undefined
    np.divide(v, norm, out=out, where=norm > 1e-12)
    return out


def _cylinder_gradient(pts: np.ndarray, obstacle, g_xy: np.ndarray) -> np.ndarray:
    d_xy = np.linalg.norm(pts[:, :2] - obstacle.centre_xy, axis=1) - obstacle.radius
    z = pts[:, 2]
    with np.errstate(invalid="ignore"):
        below, above = obstacle.z_min - z, z - obstacle.z_max
    d_z = np.maximum(below, above)
    s_z = np.where(above >= below, 1.0, -1.0)  # d d_z / d z
    g = np.zeros_like(pts)
    out_xy, out_z = np.maximum(d_xy, 0.0), np.maximum(d_z, 0.0)
    outside = np.hypot(out_xy, out_z)
    inside = outside <= 0.0
    # outside: d = hypot(max(d_xy, 0), max(d_z, 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        w_xy = np.where(inside, 0.0, out_xy / np.where(inside, 1.0, outside))
        w_z = np.where(inside, 0.0, out_z / np.where(inside, 1.0, outside))
    g[:, :2] = w_xy[:, None] * g_xy
    g[:, 2] = w_z * s_z
    # inside: d = max(d_xy, d_z)
    side = inside & (d_xy >= d_z)
    cap = inside & ~side
    g[side, :2] = g_xy[side]
    g[cap, 2] = s_z[cap]
    return g


# ---------------------------------------------------------------- potentials
def attractive_potential(xi_goal, xi_tr, kappa: float):
    """U_att = 1/2 kappa |xi^goal - xi^tr|^2 (4.5) [kappa m^2]; rows of (n, dim) arrays summed per row."""
    if _is_casadi(xi_goal) or _is_casadi(xi_tr):
        e = xi_goal - xi_tr
        return 0.5 * kappa * (e.T @ e)
    e = np.asarray(xi_goal, dtype=float) - np.asarray(xi_tr, dtype=float)
    return 0.5 * kappa * np.sum(e * e, axis=-1)


def attractive_gradient(xi_goal, xi_tr, kappa: float) -> np.ndarray:
    """dU_att / d xi^goal = kappa (xi^goal - xi^tr)."""
    return kappa * (np.asarray(xi_goal, dtype=float) - np.asarray(xi_tr, dtype=float))


def repulsive_potential(p, obstacles: Sequence, lam: float, d_star: float | None = None, d_floor: float = D_FLOOR):
    """U_rep = sum_l 1/2 lambda (1/d_l - 1/d_l^*)^2 over the obstacles with d_l <= d_l^* (4.7).

    d_star overrides every obstacle's own d_l^* [m]. numpy points give a float or (n,) array;
    CasADi points give a CasADi expression (spheres and cylinders).
    """
    if _is_casadi(p):
        import casadi as ca

        total = 0
        for ob in obstacles:
            ds = ob.d_star if d_star is None else d_star
            d = ca.fmax(signed_distance(p, ob), d_floor)
            total = total + ca.if_else(d <= ds, 0.5 * lam * (1 / d - 1 / ds) ** 2, 0)
        return total
    r, _ = repulsive_residuals(p, obstacles, d_star=d_star, d_floor=d_floor, jacobian=False)
    return 0.5 * lam * np.sum(r * r, axis=-1)


def repulsive_gradient(
    p: np.ndarray, obstacles: Sequence, lam: float, d_star: float | None = None, d_floor: float = D_FLOOR
) -> np.ndarray:
    """dU_rep / dp (numpy; same shape as p): sum_l lambda r_l dr_l/dp."""
    r, J = repulsive_residuals(p, obstacles, d_star=d_star, d_floor=d_floor)
    return lam * np.einsum("...l,...ld->...d", r, J)


def repulsive_residuals(
    p: np.ndarray, obstacles: Sequence, d_star: float | None = None, d_floor: float = D_FLOOR, jacobian: bool = True
):
    """(r, J): residuals r_l = 1/d_eff,l - 1/d_l^* where d_l <= d_l^* (else 0), so that
    U_rep = 1/2 lambda |r|^2, and J = dr/dp.

    p (dim,) -> r (L,), J (L, dim); p (n, dim) -> r (n, L), J (n, L, dim). Below the floor
    (d < d_floor) r is constant and J = 0.
    """
    pts, single = _as_points(p)
    n, dim = pts.shape
    L = len(obstacles)
    r = np.zeros((n, L))
    J = np.zeros((n, L, dim)) if jacobian else None
    for l, ob in enumerate(obstacles):
        ds = ob.d_star if d_star is None else d_star
        d = np.atleast_1d(signed_distance(pts, ob))
        active = d <= ds
        if not np.any(active):
            continue
        g = distance_gradient(pts[active], ob) if jacobian else None
        r_l, J_l = residual_from_distance(d[active], g, ds, d_floor)
        r[active, l] = r_l
        if jacobian:
            J[active, l, :] = J_l
    if single:
        return r[0], (J[0] if jacobian else None)
    return r, J


def residual_from_distance(d: np.ndarray, grad: np.ndarray | None, d_star: float, d_floor: float = D_FLOOR):
    """(r, J) of one obstacle from the signed distances d (n,) and their gradients grad (n, dim)
    (None: r only): r = 1/max(d, d_floor) - 1/d^* where d <= d^*, else 0; J = dr/dp = -grad / d^2
    (0 below the floor and beyond d^*)."""
    d = np.asarray(d, dtype=float)
    inside = d <= d_star
    d_eff = np.maximum(d, d_floor)
    r = np.where(inside, 1.0 / d_eff - 1.0 / d_star, 0.0)
    if grad is None:
        return r, None
    scale = np.where(inside & (d > d_floor), -1.0 / d_eff**2, 0.0)
    return r, scale[:, None] * grad


def obstacle_switch(xi_tr_ahead: np.ndarray, obstacles: Sequence, d_star: float | None = None) -> np.ndarray:
    """chi_l of (4.10)/(4.83): True for every obstacle within d_l^* of any of the points xi_tr_ahead.

    The thesis tests the one point xi^tr_{k + c N_p}; pass the reference from k to k + c N_p to
    also keep an obstacle switched on while the vehicle passes it (our choice, see controllers.economic.empc).
    """
    pts, _ = _as_points(xi_tr_ahead)
    out = np.zeros(len(obstacles), dtype=bool)
    for l, ob in enumerate(obstacles):
        ds = ob.d_star if d_star is None else d_star
        out[l] = bool(np.min(np.atleast_1d(signed_distance(pts, ob))) <= ds)
    return out
