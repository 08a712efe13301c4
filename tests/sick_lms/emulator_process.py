"""An emulator run as its own process (``python -m services.<dev>.emulator``), driven over stdin.

Shared by the three bridge test folders.
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import threading

from tests.conftest import ROOT


class EmulatorProcess:
    def __init__(self, module: str, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", module, *args], cwd=ROOT, stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        self._lines: queue.Queue[str] = queue.Queue()
        self._send_lock = threading.Lock()  # one command and its answer at a time (a test and its world may both send)
        threading.Thread(target=self._pump, daemon=True).start()
        ready = self.line(timeout=15.0)
        if not ready.startswith("READY "):
            raise RuntimeError(f"emulator {module} said {ready!r}: {self.proc.stderr.read() if self.proc.poll() is not None else ''}")
        self.address = ready.split(" ", 1)[1]

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self._lines.put(line.strip())

    def line(self, timeout: float = 5.0) -> str:
        return self._lines.get(timeout=timeout)

    def send(self, command: str) -> str:
        """A fault command; returns the emulator's OK/ERR line."""
        with self._send_lock:
            self.proc.stdin.write(command + "\n")
            self.proc.stdin.flush()
            return self.line()

    def stats(self) -> dict:
        return json.loads(self.send("stats"))

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.flush()
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(5)

    def __enter__(self) -> "EmulatorProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
