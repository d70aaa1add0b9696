"""Where the SITL tests put their instances (ports = the PX4 bases + instance I, see bridge.sitl.protocol).

TILTROTOR_TEST_INSTANCE_OFFSET (default 0) shifts every test instance, so that two checkouts can
run their SITL tests on one machine at the same time without sharing a port (use multiples of 500).
"""

from __future__ import annotations

import os


def instance_offset() -> int:
    """The shift added to every test instance number (environment TILTROTOR_TEST_INSTANCE_OFFSET)."""
    return int(os.environ.get("TILTROTOR_TEST_INSTANCE_OFFSET", "0"))
