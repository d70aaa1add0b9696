"""Shared fixtures: the vehicle, its models and one compiled simulator per session."""

from __future__ import annotations

import numpy as np
import pytest

from plant.coordinates import FREE_UAV, Perspective
from plant.model import Model
from plant.simulator import Simulator
from plant.vehicle import ThrustMoments, load_vehicle


@pytest.fixture(scope="session", autouse=True)
def one_blas_thread():
    """Small matrices everywhere: BLAS threads would only spin against each other on 2 cores."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        yield


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle()


@pytest.fixture(scope="session")
def models(vehicle):
    """{"uav", "load", "free_uav"} models of the default (printed) vehicle."""
    return {
        "uav": Model(vehicle, Perspective.UAV),
        "load": Model(vehicle, Perspective.LOAD),
        "free_uav": Model(vehicle, FREE_UAV),
    }


@pytest.fixture(scope="session")
def exact_models(vehicle):
    v = vehicle.with_thrust_moments(ThrustMoments.EXACT)
    return {"uav": Model(v, Perspective.UAV), "load": Model(v, Perspective.LOAD)}


@pytest.fixture(scope="session")
def simulator(vehicle):
    """A compiled simulator (its C code is cached on disk after the first run)."""
    return Simulator(vehicle)


@pytest.fixture
def rng():
    return np.random.default_rng(20181207)
