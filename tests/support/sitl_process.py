"""`tiltrotor sitl` as a test fixture: the real two-process SITL on its own instance, stopped after."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from support.ports import api_port, gcs_port, instance_offset, sitl_arguments

ROOT = Path(__file__).resolve().parents[2]
# Instances 45..49: their ports (14540/14550/14580/14600/18570 + I, the remotes given explicitly:
# `support.ports`) meet neither each other's nor those of instances 0..4 that users run.
FIRST_INSTANCE = 45 + instance_offset()


def child_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["OPENBLAS_NUM_THREADS"] = "1"
    return env


class Sitl:
    """`python -m bridge.cli sitl ARGS --instance I`, ready once it printed the connection strings."""

    def __init__(self, instance: int, *args: str, ready_timeout: float = 240.0):
        self.instance = instance
        self.argv = [
            sys.executable,
            "-m",
            "bridge.cli",
            "sitl",
            "--instance",
            str(instance),
            *sitl_arguments(instance),
            *args,
        ]
        self.proc = subprocess.Popen(
            self.argv, cwd=ROOT, env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1
        )
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._ready = threading.Event()
        self._readers = [
            threading.Thread(target=self._read, args=(self.proc.stdout, self.stdout, True), daemon=True),
            threading.Thread(target=self._read, args=(self.proc.stderr, self.stderr, False), daemon=True),
        ]
        for reader in self._readers:
            reader.start()
        deadline = time.monotonic() + ready_timeout
        while not self._ready.wait(0.2):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(f"tiltrotor sitl did not start: {self.log()}")

    def _read(self, stream, lines, is_stdout):
        for line in stream:
            lines.append(line)
            if is_stdout and "Ctrl-C stops" in line:
                self._ready.set()

    @property
    def api_url(self) -> str:
        return f"udpin://0.0.0.0:{api_port(self.instance)}"

    def api_url_of(self, k: int) -> str:
        """The MAVSDK URL of vehicle k of a --count run."""
        return f"udpin://0.0.0.0:{api_port(self.instance) + k}"

    @property
    def gcs_port(self) -> int:
        return gcs_port(self.instance)

    def log(self) -> str:
        return "".join(self.stdout[-40:]) + "".join(self.stderr[-80:])

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        for reader in self._readers:  # everything it printed, to the end
            reader.join(10)
        return self.proc.returncode

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def run_example(name: str, *args: str, timeout: float = 900.0) -> subprocess.CompletedProcess:
    """Run examples/<name>.py as a user would, with a wall-clock limit."""
    return subprocess.run(
        [sys.executable, str(ROOT / "examples" / f"{name}.py"), *args],
        cwd=ROOT,
        env=child_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
    )
