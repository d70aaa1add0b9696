"""`controllers.reference.ReferenceBlock`: the reference states of the steps ahead sampled 256 steps
at a time are those sampled every step (to round-off), and a new block is sampled exactly when the
reference, the rope length or the time grid changes."""

import numpy as np
import pytest

from bridge.mission_files import load_mission_file
from controllers.reference import ReferenceBlock, uav_reference_states
from missions import ConstantReference
from plant.coordinates import UAV

T_S = 0.012  # [s]
N = 11  # rows per step (the EMPC's N_p + 1)
Q_EQ = np.linspace(0.1, 1.0, UAV.n_q)  # stands for the hover coordinates


class Counted:
    """A reference whose window calls are counted."""

    def __init__(self, reference):
        self.reference, self.tracks, self.calls = reference, reference.tracks, []

    def window(self, t0, dt, n):
        self.calls.append(n)
        return self.reference.window(t0, dt, n)


def _states(reference, window, l):
    return uav_reference_states(window, Q_EQ, reference.tracks, l)


def test_blocked_states_are_the_per_step_samples_with_one_window_per_block():
    square = Counted(load_mission_file("ch3_square").reference)
    block = ReferenceBlock(_states, T_S, block=256)
    l = 1.0
    for k in range(600):
        t = k * T_S
        Q, Qd, Qdd = block.states(square, t, N, l)
        P, Pd, Pdd = uav_reference_states(square.reference.window(t, T_S, N), Q_EQ, square.tracks, l)
        np.testing.assert_allclose(Q, P, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Qd, Pd, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Qdd, Pdd, rtol=0, atol=1e-12)
        assert Q.shape == (N, UAV.n_q)
    # blocks start at steps 0, 246, 492: the rows of a step never run past a block's end
    assert square.calls == [256, 256, 256]
    with pytest.raises(ValueError):
        Q[0, 0] = 0.0  # read-only: a controller cannot change the block under the next steps


def test_a_new_block_when_the_reference_the_rope_or_the_grid_changes():
    a, b = Counted(ConstantReference([0.0, 0.0, 2.0])), Counted(ConstantReference([1.0, 0.0, 2.0]))
    block = ReferenceBlock(_states, T_S, block=256)
    block.states(a, 0.0, N, 1.0)
    block.states(a, T_S, N, 1.0)
    assert a.calls == [256]
    Q, _, _ = block.states(b, 2 * T_S, N, 1.0)  # another reference
    assert b.calls == [256] and Q[0, UAV.q("x")] == 1.0
    block.states(b, 3 * T_S, N, 0.9)  # another rope length
    assert b.calls == [256, 256]
    block.states(b, 3.5 * T_S, N, 0.9)  # off the block's grid
    assert b.calls == [256, 256, 256]
    block.states(b, 3.5 * T_S + 1e-12, N, 0.9)  # on it, to round-off
    assert len(b.calls) == 3
    block.states(b, 2.5 * T_S, N, 0.9)  # before the block's start
    assert len(b.calls) == 4
    block.clear()
    block.states(b, 2.5 * T_S, N, 0.9)
    assert len(b.calls) == 5
