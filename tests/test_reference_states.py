"""Reference states of the controllers (3.57), (4.92) from a mission window."""

from __future__ import annotations

import numpy as np
from support.refs import QuinticMove

from controllers.reference import load_reference_states, uav_reference_states
from plant.coordinates import LOAD, UAV


def test_reference_states_take_positions_yaw_and_derivatives(models):
    from plant.trim import hover_trim

    ref = QuinticMove([0, 0, 1], [1, 2, 2], t_start=0.0, T=2.0)
    w = ref.window(0.5, 0.1, 5)
    q_eq = hover_trim(models["load"]).q
    Q, Qd, Qdd = load_reference_states(w, q_eq, "load", 1.0)
    assert np.allclose(Q[:, LOAD.qs("x_L", "y_L", "z_L")], w.p_d[:, 0])
    assert np.allclose(Qd[:, LOAD.qs("x_L", "y_L", "z_L")], w.p_d[:, 1])
    assert np.allclose(Qdd[:, LOAD.qs("x_L", "y_L", "z_L")], w.p_d[:, 2])
    assert np.allclose(Q[:, LOAD.qs("gamma_1", "gamma_2")], q_eq[LOAD.qs("gamma_1", "gamma_2")])
    assert np.all(Qd[:, LOAD.qs("gamma_1", "alpha_R")] == 0)
    # a UAV reference for the load perspective hangs the load l below B, and back
    Q_B, _, _ = load_reference_states(w, q_eq, "uav", 0.8)
    assert np.allclose(Q_B[:, LOAD.q("z_L")], w.p_d[:, 0, 2] - 0.8)
    q_eq_B = hover_trim(models["uav"]).q
    Q_U, Qd_U, _ = uav_reference_states(w, q_eq_B, "load", 1.0)
    assert np.allclose(Q_U[:, UAV.q("z")], w.p_d[:, 0, 2] + 1.0)
    assert np.allclose(Qd_U[:, UAV.q("x")], w.p_d[:, 1, 0])
