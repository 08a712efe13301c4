"""KUKA KRC / FRI 1.x emulator over UDP on loopback, with faults on demand.

Sends a 916-byte measurement every cycle (1 ms by default) to the remote (the
bridge), takes its 376-byte answers, and measures the round trip of each (send of
measurement k -> receipt of the command reflecting k). An answer that has not
come by the next cycle counts as a miss (the KRC's own statistic). The robot
follows the commanded joint positions with one cycle of lag in CMD mode.

Run as its own process: ``python -m services.kuka_fri.emulator --remote 127.0.0.1:49938``.
Prints ``READY <host:port>`` (its own address), then reads commands on stdin:
``state MON|CMD``, ``quality N``, ``power 0|1``, ``drop N``, ``late N MS``,
``garbage N``, ``stop``, ``resume``, ``stats`` (one JSON line), ``quit``.
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from services.kuka_fri import protocol as p
from services.kuka_fri.exceptions import BadDatagram
from services.kuka_fri.protocol import parse_host_port
from shared import robot
from shared.emulation import ThreadedEmulator, serve_fault_commands

MON_CYCLES = 500  # cycles in MON before the emulated KRL program calls friStart (CMD)


@dataclass
class Faults:
    drop: int = 0  # measurements not sent (the remote sees a sequence gap)
    late: int = 0  # measurements sent late
    late_s: float = 0.0
    garbage: int = 0  # datagrams of the wrong size sent instead of a measurement
    stopped: bool = False


class KrcEmulator(ThreadedEmulator):
    """The controller side. ``start()`` runs the cycle thread; ``inject(cmd)`` applies faults."""

    def __init__(self, remote: tuple[str, int], cycle: float = 0.001, bind: tuple[str, int] = ("127.0.0.1", 0),
                 mon_cycles: int = MON_CYCLES, rt_priority: int = 0) -> None:
        self.remote = remote
        self.rt_priority = rt_priority
        self.cycle = cycle
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(bind)
        self.address = self.sock.getsockname()
        self.faults = Faults()
        self.state = p.FriState.MON
        self.quality = p.FriQuality.PERFECT
        self.power = 0x7F
        self.mon_cycles = mon_cycles
        self.krl_q = np.asarray(robot.ARM_HOME, dtype=float)  # the KRL-commanded position (cmdJntPos)
        self.offset = np.zeros(7)  # FRI offset, from the remote's answers in CMD
        self.q_msr = self.krl_q.copy()
        self.seq = 0
        self._sent: dict[int, float] = {}  # seq -> monotonic send time, awaiting an answer
        self.rtts: deque[float] = deque(maxlen=100_000)  # the latest round trips, s
        self.cycles = 0
        self.misses = 0
        self.answers = 0
        self.bad_answers = 0
        self.seq_errors = 0
        self.last_command: np.ndarray | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def inject(self, command: str) -> None:
        parts = command.split()
        if not parts:
            return
        name, args = parts[0], parts[1:]
        with self._lock:
            f = self.faults
            if name == "state":
                self.state = p.FriState[args[0].upper()]
                self.mon_cycles = 0 if self.state == p.FriState.CMD else 1 << 60
            elif name == "quality":
                self.quality = p.FriQuality(int(args[0]))
            elif name == "power":
                self.power = 0x7F if int(args[0]) else 0
            elif name == "drop":
                f.drop += int(args[0]) if args else 1
            elif name == "late":
                f.late += int(args[0]) if args else 1
                f.late_s = (float(args[1]) if len(args) > 1 else 5.0) / 1000.0
            elif name == "garbage":
                f.garbage += int(args[0]) if args else 1
            elif name == "stop":
                f.stopped = True
            elif name == "resume":
                f.stopped = False
            else:
                raise ValueError(f"unknown command {command!r}")

    def stats(self) -> dict:
        with self._lock:
            rtt = np.array(self.rtts) if self.rtts else np.zeros(1)
            return {
                "cycles": self.cycles, "answers": self.answers, "misses": self.misses,
                "miss_rate": self.misses / max(1, self.cycles), "bad_answers": self.bad_answers,
                "seq_errors": self.seq_errors,
                "rtt_p50_ms": float(np.percentile(rtt, 50) * 1e3), "rtt_p99_ms": float(np.percentile(rtt, 99) * 1e3),
                "state": self.state.name, "q_msr": self.q_msr.tolist(), "rt_priority": self.rt_priority,
            }

    thread_name = "krc-emulator"

    def _release(self) -> None:
        self.sock.close()


    # --- cycle ---
    def _measurement(self, now: float) -> bytes:
        m = p.new_measurement()
        m["head"]["sendSeqCount"] = self.seq & 0xFFFF
        intf = m["intf"]
        intf["timestamp"] = now
        intf["state"], intf["quality"] = int(self.state), int(self.quality)
        intf["desiredMsrSampleTime"] = intf["desiredCmdSampleTime"] = self.cycle
        intf["answerRate"] = self.answers / max(1, self.cycles)
        intf["missRate"] = self.misses / max(1, self.cycles)
        intf["missCounter"] = self.misses
        m["robot"]["power"] = self.power
        m["robot"]["temperature"] = 35.0
        d = m["data"]
        d["msrJntPos"] = self.q_msr
        d["cmdJntPos"] = self.krl_q
        d["cmdJntPosFriOffset"] = self.offset
        return p.encode(m)

    def _on_answer(self, buf: bytes, now: float) -> None:
        try:
            c = p.decode_command(buf)
        except BadDatagram:
            self.bad_answers += 1
            return
        refl = int(c["head"]["reflSeqCount"])
        sent = self._sent.pop(refl, None)
        if sent is None:
            self.seq_errors += 1
            return
        self.answers += 1
        self.rtts.append(now - sent)
        q = c["cmd"]["jntPos"].astype(float)
        self.last_command = q
        if self.state == p.FriState.CMD and self.power:
            self.offset = q - self.krl_q

    def _run(self) -> None:
        if self.rt_priority > 0:  # a real KRC is a realtime system; without this the emulator's own lateness counts as misses
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
            except (OSError, AttributeError):
                self.rt_priority = 0
        next_t = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_t:
                with self._lock:
                    self._cycle(now)
                next_t += self.cycle
                if next_t < now - 0.05:
                    next_t = now  # fell far behind (loaded machine): do not burst
            timeout = max(0.0, next_t - time.monotonic())
            ready, _, _ = select.select([self.sock], [], [], timeout)
            if ready:
                try:
                    buf, _ = self.sock.recvfrom(2048)
                except OSError:
                    continue
                with self._lock:
                    self._on_answer(buf, time.monotonic())

    def _cycle(self, now: float) -> None:
        f = self.faults
        # Whatever of the last cycle is unanswered now is a miss.
        self.misses += len(self._sent)
        self._sent.clear()
        self.q_msr = self.krl_q + self.offset  # one cycle of lag behind the command
        if f.stopped:
            return
        self.cycles += 1
        if self.state == p.FriState.MON and self.cycles >= self.mon_cycles:
            self.state = p.FriState.CMD
        self.seq = (self.seq + 1) & 0xFFFF
        if f.drop:
            f.drop -= 1
            return
        if f.garbage:
            f.garbage -= 1
            self.sock.sendto(b"\xAA" * 100, self.remote)
            return
        if f.late:
            f.late -= 1
            time.sleep(f.late_s)
        self._sent[self.seq] = time.monotonic()
        self.sock.sendto(self._measurement(now), self.remote)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="KUKA FRI 1.x controller emulator (UDP)")
    parser.add_argument("--remote", required=True, help="host:port of the bridge")
    parser.add_argument("--bind", default="127.0.0.1:0", help="own host:port")
    parser.add_argument("--cycle", type=float, default=0.001, help="s between measurements")
    parser.add_argument("--mon-cycles", type=int, default=MON_CYCLES, help="cycles in MON before CMD")
    parser.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority of the cycle thread (0: off)")
    args = parser.parse_args(argv)
    with KrcEmulator(parse_host_port(args.remote), args.cycle, parse_host_port(args.bind), args.mon_cycles, args.rt_priority) as emu:
        return serve_fault_commands(emu, f"{emu.address[0]}:{emu.address[1]}", errors=(ValueError, KeyError, IndexError))


if __name__ == "__main__":
    sys.exit(main())
