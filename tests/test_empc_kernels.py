"""The EMPC's compiled step around its QP (`controllers.economic.kernels`) against its numpy form,
and the EMPC flown with the numpy form against the compiled one."""

import math

import numpy as np
import pytest

from controllers.economic.empc import EmpcLayout
from controllers.economic.kernels import EmpcKernels
from controllers.registry import make_controller
from missions import ConstantReference
from missions.obstacles import Sphere
from plant.rotations import wrap_angle
from plant.sensors import SensorNoise, measure
from plant.simulator import Simulator

N_X, N_Q, I_PSI = 20, 10, 5
PAIRS = np.array([[0, 1], [10, 11], [20, 21]])


def _kernels(rng, compiled: bool):
    L = EmpcLayout(n=24, m=4, N_p=10, N_c=5)
    decay = 0.9 ** np.arange(1, L.N_p + 1)
    u_min, u_max = -np.ones(4), np.ones(4)
    kernels = EmpcKernels(
        L, N_X, N_Q, I_PSI, PAIRS, decay, rng.normal(size=(L.n, L.n_v)), rng.normal(size=(L.m, L.n_v)),
        np.abs(rng.normal(size=L.n)), u_min, u_max,
    )  # fmt: skip
    if not compiled:
        kernels._lib = None  # the numpy fallback
    return kernels, L


def test_compiled_empc_step_matches_numpy():
    rng = np.random.default_rng(5)
    compiled, L = _kernels(rng, True)
    if not compiled.compiled:
        pytest.skip("no C compiler")
    reference, _ = _kernels(np.random.default_rng(5), False)
    for trial in range(6):
        x, q_tr, qdot_tr = rng.normal(size=N_X), rng.normal(size=N_Q), rng.normal(size=N_Q)
        x[I_PSI] = q_tr[I_PSI] + (trial - 3) * 2.5  # yaw errors beyond +-pi are wrapped
        integral, eta0 = rng.normal(size=4), rng.normal(size=3)
        eta_plan, z_plan = rng.normal(size=(L.N_p, 3)), rng.normal(size=(L.N_c, 4))
        psi = rng.uniform(-4.0, 4.0)
        c, s = math.cos(psi), math.sin(psi)
        a = compiled.start(x, q_tr, qdot_tr, integral, eta0, eta_plan, z_plan, c, s)
        b = reference.start(x, q_tr, qdot_tr, integral, eta0, eta_plan, z_plan, c, s)
        for u, v in zip(a, b, strict=True):
            np.testing.assert_allclose(u, v, rtol=1e-13, atol=1e-13)
        assert a[2][I_PSI] == wrap_angle(float(x[I_PSI] - q_tr[I_PSI]))  # the same wrap, bit for bit
        # z: the previous plan shifted, its last entry zero
        np.testing.assert_array_equal(a[0][L.z_block].reshape(L.N_c, 4), np.vstack([z_plan[1:], np.zeros(4)]))
        v = rng.normal(size=L.n_v) * (1.0 + 2.0 * (trial % 2))  # some commands clipped
        u0 = rng.normal(size=4) * 0.5
        fa, fb = compiled.finish(v, u0, c, s), reference.finish(v, u0, c, s)
        np.testing.assert_allclose(fa[0], fb[0], rtol=1e-13, atol=1e-13)
        assert fa[1] == fb[1]
        np.testing.assert_allclose(fa[2], fb[2], rtol=1e-13, atol=1e-13)
        assert np.all(fa[0] >= -1.0) and np.all(fa[0] <= 1.0)


def test_empc_with_the_numpy_fallback_flies_the_same_commands(vehicle):
    """The EMPC flown towards a goal inside a sphere (avoiding: the goal free, no-fly rows) with its
    compiled kernels and, on the same states, with their numpy fallback: the same commands to
    round-off."""
    sphere = Sphere(centre=np.array([1.0, 0.0, 2.5]), radius=0.3, d_star=0.5)
    compiled = make_controller("empc", vehicle, {}, obstacles=[sphere])
    fallback = make_controller("empc", vehicle, {}, obstacles=[sphere])
    if not compiled._kernels.compiled:
        pytest.skip("no C compiler")
    fallback._kernels._lib = None
    reference = ConstantReference([1.0, 0.02, 2.5], psi=0.4)
    sim = Simulator(vehicle)
    state = sim.reset_hover((0.0, 0.0, 2.5))
    meas = measure(state, SensorNoise(enabled=False), np.random.default_rng(0))
    compiled.reset(meas, reference)
    fallback.reset(meas, reference)
    for k in range(60):
        a = compiled.update(state.t, meas, reference)
        b = fallback.update(state.t, meas, reference)
        np.testing.assert_allclose(a.u, b.u, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(a.diagnostics.goal, b.diagnostics.goal, rtol=1e-10, atol=1e-10)
        state = sim.step(a.u)
        meas = measure(state, SensorNoise(enabled=False), np.random.default_rng(k))
    assert a.diagnostics.extra["avoiding"] and a.diagnostics.solver_failures == 0
