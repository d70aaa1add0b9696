"""Where the SITL tests put their instances and which UDP ports they use.

TILTROTOR_TEST_INSTANCE_OFFSET (default 0) shifts every test instance, so that two checkouts can
run their SITL tests on one machine at the same time without sharing a port (use multiples of 250).

The product's layout is PX4's (`bridge.sitl.protocol`): every instance sends its GCS link to the
real 14550 and instances above 9 send their API link to 14549. Tests must not use those shared ports
(other checkouts test at the same time, a user may run QGroundControl), so a test instance I gets its
own remotes, derived from I and so from the offset: GCS to 14550+I, API to 14540+I (`ports_of`).
The local ports (18570+I, 14580+I, 14600+I) are the product's.
"""

from __future__ import annotations

import os

from bridge.sitl.protocol import API_REMOTE_PORT, GCS_REMOTE_PORT, Endpoint, Ports


def instance_offset() -> int:
    """The shift added to every test instance number (environment TILTROTOR_TEST_INSTANCE_OFFSET)."""
    return int(os.environ.get("TILTROTOR_TEST_INSTANCE_OFFSET", "0"))


def gcs_port(instance: int) -> int:
    """The GCS remote port of test instance I (14550+I; never the real 14550 for I > 0)."""
    return GCS_REMOTE_PORT + int(instance)


def api_port(instance: int) -> int:
    """The API remote port of test instance I (14540+I)."""
    return API_REMOTE_PORT + int(instance)


def ports_of(instance: int) -> Ports:
    """The ports of test instance I: the product's local ports, the test's own remotes."""
    ports = Ports.for_instance(instance, gcs_port=gcs_port(instance))
    return Ports(
        ports.gcs_remote,
        ports.gcs_local,
        Endpoint(ports.api_remote.host, api_port(instance)),
        ports.api_local,
        ports.companion,
    )


def remotes(instance: int) -> dict:
    """`AutopilotConfig` fields of test instance I's remotes (`AutopilotConfig(instance=I, **remotes(I))`)."""
    ports = ports_of(instance)
    return {"gcs_remote": ports.gcs_remote, "api_remote": ports.api_remote}


def autopilot_arguments(instance: int) -> list[str]:
    """`tiltrotor autopilot` options for test instance I's remotes."""
    return ["--gcs-url", f"127.0.0.1:{gcs_port(instance)}", "--api-url", f"127.0.0.1:{api_port(instance)}"]


def sitl_arguments(instance: int) -> list[str]:
    """`tiltrotor sitl` options for test instance I's remotes (vehicle k of --count: API 14540+I+k)."""
    return ["--gcs-port", str(gcs_port(instance)), "--api-port", str(api_port(instance))]
