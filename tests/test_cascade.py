"""The cascade's own parts (Appendix B.4): the attitude reference filter and the loop timing."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.base import Status
from controllers.cascade import ReferenceFilter


def test_reference_filter_derivatives_are_consistent():
    """The filter's output settles at the held input, and each reported derivative is the time
    derivative of the one before (finite differences over the 12 ms steps)."""
    T = 0.012
    f = ReferenceFilter(25.0, T, y0=0.0)
    f.r = 0.1
    rows = []
    for _ in range(200):
        rows.append(f.derivatives())
        f.step()
    rows = np.array(rows)
    assert rows[-1, 0] == pytest.approx(0.1, abs=1e-6)
    assert np.all(rows[:, 0] <= 0.1 + 1e-12)  # critically damped: no overshoot
    for j in range(4):
        fd = np.gradient(rows[:, j], T)
        scale = np.abs(rows[:, j + 1]).max()
        assert np.max(np.abs(fd[5:-5] - rows[5:-5, j + 1])) < 0.05 * scale


def test_cascade_runs_the_outer_loop_every_tenth_step(vehicle):
    from controllers.registry import make_controller
    from missions import load_mission, resolve_mission
    from plant.sensors import SensorNoise, measure
    from plant.simulator import Simulator

    mission = load_mission(resolve_mission("ch4_square_yaw"))
    controller = make_controller("rmpc", vehicle)
    assert controller.period_s == pytest.approx(0.012) and controller.ratio == 10
    sim = Simulator(vehicle, period_s=controller.period_s)
    state = sim.reset_hover((0.0, 0.0, 1.5), 0.0)
    rng = np.random.default_rng(0)
    noise = SensorNoise(enabled=False)
    controller.reset(measure(state, noise, rng), mission.reference)
    outer_steps = []
    for k in range(30):
        command = controller.update(state.t, measure(state, noise, rng), mission.reference)
        loops = command.diagnostics.loops
        if loops.outer_s is not None:
            outer_steps.append(k)
            assert loops.outer_cpu_s > 0 and command.diagnostics.in_tube is not None
            assert command.diagnostics.prediction.dt_s == pytest.approx(0.12)
        else:
            assert loops.outer_cpu_s is None and command.diagnostics.prediction is None
        assert loops.inner_s > 0 and loops.inner_cpu_s > 0
        state = sim.step(command.u)
    assert outer_steps == [0, 10, 20]
    # at hover the attitude references are the hover attitude (4.86)
    assert command.diagnostics.extra["theta_r"] == pytest.approx(controller.theta_eq, abs=5e-3)


def test_an_outer_error_holds_the_attitude_references_and_is_counted(vehicle):
    """Fault injection: the outer policy raises at its second step; the inner loop keeps flying on the
    held references, the error is counted, and the outer loop resumes at the next outer step."""
    from controllers.cascade import CascadeController
    from controllers.inner.loop import InnerLoop
    from controllers.tube.rmpc import Rmpc
    from missions import load_mission, resolve_mission
    from plant.sensors import SensorNoise, measure
    from plant.simulator import Simulator

    class FailingOnce(Rmpc):
        calls = 0

        def update(self, state, reference):
            FailingOnce.calls += 1
            if FailingOnce.calls == 2:
                raise RuntimeError("injected")
            return super().update(state, reference)

    mission = load_mission(resolve_mission("ch4_square_yaw"))
    controller = CascadeController(InnerLoop(vehicle), FailingOnce(vehicle), vehicle, name="rmpc")
    sim = Simulator(vehicle, period_s=controller.period_s)
    state = sim.reset_hover((0.0, 0.0, 1.5), 0.0)
    rng = np.random.default_rng(0)
    noise = SensorNoise(enabled=False)
    controller.reset(measure(state, noise, rng), mission.reference)
    statuses, details = [], []
    for _ in range(35):
        command = controller.update(state.t, measure(state, noise, rng), mission.reference)
        statuses.append(command.diagnostics.status)
        details.append(command.diagnostics.detail)
        assert np.all(np.isfinite(command.u))
        state = sim.step(command.u)
    assert statuses[10] is Status.FALLBACK and "injected" in details[10]
    assert statuses[20] is Status.OPTIMAL and statuses[:10] == [Status.OPTIMAL] * 10
    assert command.diagnostics.extra["outer_errors"] == 1 and command.diagnostics.solver_failures >= 1
