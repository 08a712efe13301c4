"""What every device emulator shares: its loop on a thread, and the fault-command console.

An emulator runs as its own process (``python -m services.<bridge>.emulator``):
it prints ``READY <address>`` and then takes one fault command a line on stdin
(``quit`` ends it, ``stats`` prints its counters as JSON where it has them).
"""

from __future__ import annotations

import json
import sys
import threading
from collections.abc import Iterable


class ThreadedEmulator:
    """Lifecycle of an emulator: ``_run`` on a daemon thread from start() to close().

    Subclasses set ``thread_name``, create ``self._stop`` (an Event) and
    ``self._thread = None`` in ``__init__``, and free their device in ``_release``.
    """

    thread_name = "emulator"
    _stop: threading.Event
    _thread: threading.Thread | None

    def _run(self) -> None:
        raise NotImplementedError(f"{type(self).__name__} must implement its device loop _run")

    def _release(self) -> None:
        """Close the transport (socket, pty, bus) once the loop has stopped."""

    def start(self):
        self._thread = threading.Thread(target=self._run, name=self.thread_name, daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._release()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


def serve_fault_commands(emu, address: str, errors: tuple[type[Exception], ...] = (ValueError,),
                         lines: Iterable[str] | None = None) -> int:
    """Print READY, then apply each stdin line with ``emu.inject`` and answer OK or ERR."""
    print(f"READY {address}", flush=True)
    for line in sys.stdin if lines is None else lines:
        line = line.strip()
        if line == "quit":
            break
        if line == "stats" and hasattr(emu, "stats"):
            print(json.dumps(emu.stats()), flush=True)
            continue
        try:
            emu.inject(line)
            print(f"OK {line}", flush=True)
        except errors as exc:
            print(f"ERR {exc}", flush=True)
    return 0
