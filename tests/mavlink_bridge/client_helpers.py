"""Helpers shared by the real-client tests: MAVProxy and a subprocess's output lines."""

from __future__ import annotations

import os
import queue
import shutil
import subprocess
import sys
import threading
import time


def mavproxy_script() -> str | None:
    """Path of mavproxy.py next to this interpreter (or on PATH); None when not installed."""
    return shutil.which("mavproxy.py", path=os.path.dirname(sys.executable)) or shutil.which(
        "mavproxy.py"
    )


def start_mavproxy(
    port: int, state_dir: str | os.PathLike[str], master: str = "udpout"
) -> subprocess.Popen[str]:
    """MAVProxy, non-interactive, on ``MASTER:127.0.0.1:port`` (udpout: it sends to the
    port; udpin: it listens there, as a ground station does), driven through its stdin."""
    script = mavproxy_script()
    if script is None:
        raise FileNotFoundError("mavproxy.py is not installed")
    return subprocess.Popen(
        [
            sys.executable,
            script,
            f"--master={master}:127.0.0.1:{port}",
            "--default-modules=arm,mode,param,wp",
            f"--state-basedir={state_dir}",
            "--streamrate=4",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=state_dir,
    )


class Lines:
    """Collects a subprocess's output lines on a thread, for polling without blocking."""

    def __init__(self, proc: subprocess.Popen[str], name: str = "MAVProxy") -> None:
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        self.name = name
        assert proc.stdout is not None
        self._thread = threading.Thread(target=self._pump, args=(proc,), daemon=True)
        self._thread.start()

    def _pump(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            self.lines.put(line)

    def wait_for(self, text: str, timeout_s: float) -> str:
        """The first line (seen so far or arriving within ``timeout_s``) containing ``text``."""
        deadline = time.monotonic() + timeout_s
        while True:
            for line in self.seen:
                if text in line:
                    return line
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise AssertionError(
                    f"{self.name} never printed {text!r}; output:\n{''.join(self.seen)}"
                )
            try:
                self.seen.append(self.lines.get(timeout=min(remaining, 0.2)))
            except queue.Empty:
                pass


def stop_process(proc: subprocess.Popen[str], timeout_s: float = 10.0) -> int:
    """Terminate ``proc`` (SIGTERM, then SIGKILL after ``timeout_s``); its exit status."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout_s)
    return int(proc.returncode)
