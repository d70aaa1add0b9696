"""`tiltrotor autopilot` as a test fixture: the real process on its own instance, stopped after.

Instances 140..149 are the autopilot's test modules': their ports (14540/14550/14580/14600/18570 + I,
the remotes given explicitly: `support.ports`) meet neither those of instances 0..9 (users,
examples) nor 70..79 (the companion's tests).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

from support.ports import api_port, autopilot_arguments, gcs_port, instance_offset
from support.sitl_process import ROOT, child_env

__all__ = ["FIRST_INSTANCE", "ROOT", "AutopilotProcess", "child_env"]

FIRST_INSTANCE = 140 + instance_offset()


class AutopilotProcess:
    """`python -m bridge.cli autopilot --instance I ARGS`, ready once it printed its connection strings."""

    def __init__(self, instance: int, *args: str, ready_timeout: float = 120.0):
        self.instance = instance
        self.argv = [
            sys.executable,
            "-m",
            "bridge.cli",
            "autopilot",
            "--instance",
            str(instance),
            *autopilot_arguments(instance),
            *args,
        ]
        self.proc = subprocess.Popen(
            self.argv, cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        ready = threading.Event()

        def read(stream, sink, marker):
            for line in stream:
                sink.append(line)
                if marker and marker in line:
                    ready.set()

        threading.Thread(target=read, args=(self.proc.stdout, self.stdout, "companion:"), daemon=True).start()
        threading.Thread(target=read, args=(self.proc.stderr, self.stderr, None), daemon=True).start()
        deadline = time.monotonic() + ready_timeout
        while not ready.wait(0.2):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"autopilot did not start: {''.join(self.stderr)[-2000:]}")

    @property
    def api_port(self) -> int:
        return api_port(self.instance)

    @property
    def gcs_port(self) -> int:
        return gcs_port(self.instance)

    @property
    def companion_port(self) -> int:
        return 14600 + self.instance

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 10.0, sig: int = signal.SIGINT) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode
