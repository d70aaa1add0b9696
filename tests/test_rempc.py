"""The REMPC (4.3, Algorithm 4.3): planar obstacles, potentials, the affine plan, the SQP, flights."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.base import Status
from controllers.tube.outer_policy import OuterState
from controllers.tube.rempc import Disc, Rempc, _disc_residuals, planar_obstacles
from missions import Cylinder, Prism, Sphere, load_mission, resolve_mission


@pytest.fixture(scope="module")
def mission():
    return load_mission(resolve_mission("ch4_obstacles"))


@pytest.fixture(scope="module")
def rempc(vehicle, mission):
    return Rempc(vehicle, obstacles=mission.obstacles)


def test_planar_obstacles_cover_the_solids():
    sphere = Sphere(np.array([1.0, 2.0, 1.5]), 0.4, 0.5)
    cyl = Cylinder(np.array([-1.0, 0.0]), 0.3, 0.0, 3.0, 0.5)
    prism = Prism(np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 2.0]]), 0.0, 2.0, 0.5)
    discs = planar_obstacles([sphere, cyl, prism])
    assert np.allclose(discs[0].centre_xy, [1.0, 2.0]) and discs[0].radius == 0.4
    assert np.allclose(discs[1].centre_xy, [-1.0, 0.0]) and discs[1].radius == 0.3
    # the prism's circle contains its footprint
    assert np.all(np.linalg.norm(prism.vertices_xy - discs[2].centre_xy, axis=1) <= discs[2].radius + 1e-12)


def test_repulsive_residuals_and_their_gradient():
    """r = 1/d - 1/d* inside d*, 0 beyond (4.7), and dr/dp by finite differences."""
    ob = Disc(np.array([0.0, 0.0]), 0.4, 0.5)
    pts = np.array([[0.6, 0.1], [0.0, -0.7], [2.0, 0.0]])
    r, J = _disc_residuals(pts, ob)
    d = np.linalg.norm(pts, axis=1) - 0.4
    assert np.allclose(r[:2], 1 / d[:2] - 1 / 0.5) and r[2] == 0.0
    h = 1e-7
    for k in range(2):
        e = np.eye(2)[k]
        fd = (_disc_residuals(pts + h * e, ob)[0] - _disc_residuals(pts - h * e, ob)[0]) / (2 * h)
        assert np.allclose(J[:, k], fd, atol=1e-5)


def test_affine_plan_is_the_nominal_simulation(rempc, rng):
    """Every map a + S w of the plan equals simulating the nominal model step by step with w."""
    tu = rempc.tuning
    N, Nc, m = tu.N_p, tu.N_c, 2
    ref = np.zeros((N + 1, 3, 2))
    ref[:, 2, :] = rng.uniform(-1, 1, 2)
    zeta, A, B, K = rempc.models(ref, N)
    x0 = 0.05 * rng.normal(size=10)
    rempc._delta0 = np.array([0.02, -0.1])
    plan = rempc._affine_plan(x0, A[0], B[0], K[0])
    w = rng.normal(size=(Nc + N) * m)
    c, delta = w[: Nc * m].reshape(Nc, m), w[Nc * m :].reshape(N, m)
    x, d = x0.copy(), rempc._delta0.copy()
    for i in range(N):
        xt = x.copy()
        xt[:2] -= d
        g = K[0] @ xt + (c[i] if i < Nc else 0.0)
        assert np.allclose(plan.g_a[i] + plan.g_S[i] @ w, g)
        x = A[i] @ x + B[i] @ g
        x[8:] -= tu.period_s * d
        d = delta[i]
        xt = x.copy()
        xt[:2] -= d
        assert np.allclose(plan.states_a[i] + plan.states_S[i] @ w, xt)
        assert np.allclose(plan.pos_a[i] + plan.pos_S[i] @ w, x[:2])
    rempc._delta0 = np.zeros(2)


def _fly_outer_model(policy, mission, seconds):
    """The policy on the nonlinear outer model (B.31) (RK4, Upsilon held for 120 ms)."""
    model = policy.model
    f = lambda X, U: np.asarray(model.f(X, U)).ravel()  # noqa: E731
    X = np.r_[0.0, 0.0, model.gamma_eq, np.zeros(4)]
    policy.reset(OuterState(0.0, X[:4], X[4:]), mission.reference)
    path, goals, statuses = [], [], []
    for k in range(int(seconds / 0.12)):
        cmd = policy.update(OuterState(0.12 * k, X[:4], X[4:]), mission.reference)
        statuses.append(cmd.diagnostics.status)
        goals.append(cmd.plan.goal_xy[0])  # xi^goal_k, world x, y
        h = 0.01
        for _ in range(12):
            k1 = f(X, cmd.Upsilon)
            k2 = f(X + h / 2 * k1, cmd.Upsilon)
            k3 = f(X + h / 2 * k2, cmd.Upsilon)
            k4 = f(X + h * k3, cmd.Upsilon)
            X = X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        path.append(X[:2].copy())
    return np.array(path), np.array(goals), statuses


def test_rempc_avoids_the_obstacles_on_the_outer_model(vehicle, mission):
    """On (B.31) the nominal and the vehicle stay out of every disc, pass all three obstacles and
    come back to the path; xi^goal stays out of the obstacles too (4.81)."""
    policy = Rempc(vehicle, obstacles=mission.obstacles)
    path, goals, statuses = _fly_outer_model(policy, mission, mission.duration)
    discs = policy.obstacles
    for ob in discs:
        assert np.min(np.linalg.norm(path - ob.centre_xy, axis=1)) > ob.radius
        assert np.min(np.linalg.norm(goals - ob.centre_xy, axis=1)) > ob.radius - 1e-6
    assert path[-1, 0] > 9.9 and abs(path[-1, 1]) < 0.1  # at the end of the line, back on the path
    assert np.max(np.abs(path[:, 1])) > 0.4  # it did go round
    assert statuses.count(Status.OPTIMAL) == len(statuses)


def test_rempc_short_flight_on_the_plant(vehicle, mission):
    """The cascade with the REMPC flies the start of ch4_obstacles (towards the first obstacle)."""
    from bridge.flight import fly

    result = fly(dataclasses.replace(mission, duration=8.0), "rempc")
    s = result.summary
    assert s["outcome"] == "completed"
    assert s["controller_errors"] == 0 and s["input_limit_violations"] == 0 and s["saturated_steps"] == 0
    assert {"inner", "outer"} <= set(s["step_time_ms"])
    # the noisy start is off the nominal: the first outer steps are out of R_k, then it holds (measured
    # 0.91); the one-step residual is rarely in W (0.06): W does not bound the flight's mismatch
    verdicts = [c.in_reachable_set for c in result.log.tube_check if c is not None]
    assert verdicts[0] is False and 0.8 < s["tube_containment"] < 1.0
    assert s["tube_first_section_containment"] == 0.0 and s["tube_disturbance_in_W"] < 0.2


@pytest.mark.slow
def test_ch4_obstacles_rempc(mission):
    """Acceptance: the REMPC passes all three obstacles in the plane with clearance > 0, returns to
    the path, and no input leaves its limits."""
    from bridge.flight import fly

    result = fly(mission, "rempc")
    s = result.summary
    assert s["outcome"] == "completed"
    assert s["min_obstacle_clearance_m"] > 0.0 and s["no_fly_violations"] == 0
    assert s["input_limit_violations"] == 0
    x = np.array(result.log.x_uav)
    assert x[-1, 0] > 9.8 and abs(x[-1, 1]) < 0.15  # returned to the path at its end
    assert np.ptp(x[int(5 / 0.012) :, 2]) < 0.3  # in the plane: altitude held by the inner loop
    assert s["saturated_steps"] == 0
    assert 0.9 < s["tube_containment"] < 0.97  # measured 0.940 (the exact reachable set: 0.934)
    assert s["tube_disturbance_in_W"] < 0.1  # measured 0.045


def test_ipopt_and_sqp_agree_where_the_problem_is_convex(vehicle, mission):
    """Far from the obstacles (no potential, no no-fly row) the REMPC problem is a QP: IPOPT on the
    CasADi NLP and the sequential QP give the same first input."""
    from controllers.tube.rempc import RempcTuning

    commands = []
    for solver in ("sqp", "ipopt"):
        policy = Rempc(vehicle, RempcTuning(solver=solver), obstacles=mission.obstacles)
        X = np.r_[0.02, -0.01, policy.model.gamma_eq, 0.05, 0.0, 0.0, 0.0]
        policy.reset(OuterState(0.0, X[:4], X[4:]), mission.reference)
        policy._nominal[[0, 4]] = 0.05, -0.1  # a nominal off the reference: the QP has work to do
        cmd = policy.update(OuterState(4.0, X[:4], X[4:]), mission.reference)
        assert cmd.diagnostics.status is Status.OPTIMAL
        commands.append(cmd.Upsilon)
    assert np.abs(commands[0]).max() > 0.05  # not a trivial step
    assert np.allclose(commands[0], commands[1], atol=1e-4)


def test_no_fly_side_is_chosen_per_direction_of_travel(vehicle):
    """A square round an obstacle: the side chosen on one leg (passing it on the left, travelling +x)
    must not be imposed on a leg travelling the other way past it (-y, west of it), where "left" is
    the disc's far side. Each ahead point's halfspace keeps the side of the disc the point is on
    (n . (p - c) > 0); with one side per obstacle the second leg's normal pointed east (n . v = -0.5)."""
    ob = Disc(np.array([0.5, -0.85]), 0.2, 0.5)
    policy = Rempc(vehicle, obstacles=[Cylinder(ob.centre_xy, ob.radius, 0.0, 10.0, ob.d_star)])
    leg_1 = np.array([[0.0, 0.0]])  # travelling +x, the disc to the right: passes on the left
    normals, near = policy._normals(leg_1, ob, np.array([[0.6, 0.0]]), 0)
    assert near[0] and np.allclose(normals[0], [0.0, 1.0])
    leg_4 = np.array([[0.0, 0.3]])  # travelling -y west of the disc: passes on its west (right) side
    normals, near = policy._normals(leg_4, ob, np.array([[0.0, -0.6]]), 0)
    assert near[0] and np.allclose(normals[0], [-1.0, 0.0])
    assert normals[0] @ (leg_4[0] - ob.centre_xy) > 0.0
    # the first leg's choice is kept while travelling that way, even from the other side
    normals, _ = policy._normals(np.array([[0.0, -1.0]]), ob, np.array([[0.6, 0.0]]), 0)
    assert np.allclose(normals[0], [0.0, 1.0])


def test_rempc_flies_a_square_past_a_fence_inside_its_keep_out():
    """The SITL matrix cell rempc x upload+file+fence in one process: the uploaded 1 m square, started
    at 2.5 m climbing at 0.6 m/s, with the exclusion circle (r 0.2 m) 0.65 m beside its first leg,
    inside the REMPC's keep-out (r + the body's 0.41 m + the tube's extent). It completes near the
    square: with one no-fly side per obstacle the last leg's rows pushed it to x = 2.9 m (x MSE 0.43 m^2);
    measured now x MSE 8.4e-3 m^2 (the EMPC 1.2e-2), B within x -0.38 .. 1.06 m."""
    import math

    from bridge.flight import fly
    from bridge.sitl.mission_reference import DEG_E7, MissionItem, mission_from_items

    home = (-19.8697, -43.9640, 800.0)

    def at(east: float, north: float) -> tuple[int, int]:
        lat = home[0] + math.degrees(north / 6378137.0)
        lon = home[1] + math.degrees(east / (6378137.0 * math.cos(math.radians(home[0]))))
        return int(round(lat * DEG_E7)), int(round(lon * DEG_E7))

    square = [(1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)]
    items = [MissionItem(k, 6, 16, 0.0, 1.0, 0.0, math.nan, *at(e, n), 3.0) for k, (e, n) in enumerate(square)]
    fence = [MissionItem(0, 5, 5004, 0.2, 0.0, 0.0, math.nan, *at(0.5, -0.85), 0.0, mission_type=1)]
    mission = mission_from_items(
        items, fence, home=home, start=(0.0, 0.02, 2.5), on_ground=False, velocity=(0.0, 0.0, 0.6), controller="rempc"
    )
    result = fly(mission, "rempc", seed=1)
    s = result.summary
    assert s["outcome"] == "completed" and s["no_fly_violations"] == 0 and s["min_obstacle_clearance_m"] > 0.0
    assert s["mse"]["x"] < 0.03 and s["mse"]["y"] < 0.03
    B = np.array(result.log.x_uav)[:, :2]
    assert B[:, 0].max() < 1.3 and B[:, 1].max() < 1.3  # never pushed far past the square's corners
