"""The FRI bridge against real UDP on loopback: deterministic timing checks, then the emulator."""

import socket
import threading

import numpy as np
import pytest

from services.kuka_fri import protocol as p
from services.kuka_fri.bridge import SAFETY_HOLD, FriBridge, FriSettings
from services.kuka_fri.emulator import KrcEmulator
from shared import robot, safety
from tests.conftest import wait_until


@pytest.fixture
def controller():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    yield s
    s.close()


def meas(seq, state=p.FriState.CMD):
    m = p.new_measurement()
    m["head"]["sendSeqCount"] = seq
    m["intf"]["state"], m["intf"]["quality"] = state, p.FriQuality.PERFECT
    m["intf"]["desiredMsrSampleTime"] = m["intf"]["desiredCmdSampleTime"] = 0.001
    m["robot"]["power"] = 0x7F
    m["data"]["cmdJntPos"] = robot.ARM_HOME
    return p.encode(m)


def test_answers_carry_counters_and_timing_faults_are_counted(controller):
    joints = []
    b = FriBridge(FriSettings(bind=("127.0.0.1", 0), publish_rate=1000.0), joints.append)
    try:
        addr = controller.getsockname()
        b.handle_datagram(meas(10), addr, now=100.000)
        b.handle_datagram(meas(11), addr, now=100.001)
        b.handle_datagram(meas(15), addr, now=100.005)  # 12, 13, 14 never came
        b.handle_datagram(meas(16), addr, now=100.020)  # 19 ms for one cycle: late
        b.handle_datagram(b"\x00" * 100, addr, now=100.021)  # not a measurement
        answers = [p.decode_command(controller.recvfrom(2048)[0]) for _ in range(4)]
        assert [int(a["head"]["reflSeqCount"]) for a in answers] == [10, 11, 15, 16]
        assert [int(a["head"]["sendSeqCount"]) for a in answers] == [1, 2, 3, 4]
        np.testing.assert_allclose(answers[0]["cmd"]["jntPos"], robot.ARM_HOME, atol=1e-6)  # no cmd/arm: hold
        c = b.counters
        assert (c["missing_frames"], c["late_datagrams"], c["bad_datagrams"], c["answers"]) == (3, 1, 1, 4)
        assert c["stale_command_cycles"] == 4
        b.set_command(np.full(7, 1.0), now=100.020)
        b.handle_datagram(meas(17), addr, now=100.021)
        q = p.decode_command(controller.recvfrom(2048)[0])["cmd"]["jntPos"]
        np.testing.assert_allclose(q, np.asarray(robot.ARM_HOME) + 0.001, atol=1e-6)
        b.handle_datagram(meas(18), addr, now=100.021 + 0.25)  # cmd/arm now older than cmd_timeout
        q2 = p.decode_command(controller.recvfrom(2048)[0])["cmd"]["jntPos"]
        np.testing.assert_array_equal(q2, q)
        assert b.health()["hold_reason"] == "cmd/arm stale"
        assert joints and joints[-1]["q"].shape == (7,)
    finally:
        b.close()


class Running:
    def __init__(self, **kw):
        self.joints: list[dict] = []
        self.bridge = FriBridge(FriSettings(bind=("127.0.0.1", 0), **kw), self.joints.append)
        self.emu = KrcEmulator(self.bridge.address, cycle=0.002, mon_cycles=50)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.bridge.run, args=(self.stop,), daemon=True)

    def __enter__(self):
        self.thread.start()
        self.emu.start()
        return self

    def __exit__(self, *exc):
        self.emu.close()
        self.stop.set()
        self.thread.join(5)
        self.bridge.close()

    def command(self, qd, seconds):
        end = threading.Event()
        t = threading.Timer(seconds, end.set)
        t.start()
        while not end.wait(0.01):
            self.bridge.set_command(qd)


def test_monitor_then_command_then_hold_against_the_emulator():
    with Running() as run:
        wait_until(lambda: run.bridge.mode == "mirror", what="monitor mode")
        wait_until(lambda: run.emu.state == p.FriState.CMD, what="CMD mode")
        home = run.emu.q_msr.copy()
        run.command(np.full(7, 0.2), 0.3)
        moved = run.emu.q_msr - home
        assert np.all(moved > 0.005)  # clearly moved (how far depends on how many cycles a loaded machine runs)
        assert np.all(moved <= 0.2 * (0.3 + run.bridge.settings.cmd_timeout) + 1e-6)
        wait_until(lambda: run.bridge.reason == "cmd/arm stale", timeout=1.0, what="stale hold")
        held = run.emu.q_msr.copy()
        wait_until(lambda: run.bridge.counters["stale_command_cycles"] > 50, what="holding")
        np.testing.assert_allclose(run.emu.q_msr, held, atol=1e-6)
        run.emu.inject("quality 1")
        run.command(np.full(7, 0.2), 0.1)
        assert run.bridge.reason == "quality below OK" and run.bridge.counters["low_quality_cycles"] > 0
        np.testing.assert_allclose(run.emu.q_msr, held, atol=1e-6)
        assert run.joints[-1]["q"] == pytest.approx(held, abs=1e-5)


def test_emulator_faults_are_counted_and_survived():
    with Running(device_timeout=0.2) as run:
        wait_until(lambda: run.bridge.counters["answers"] > 20, what="answers")
        run.emu.inject("drop 5")
        run.emu.inject("garbage 2")
        run.emu.inject("late 2 20")
        c = run.bridge.counters
        wait_until(lambda: c["missing_frames"] >= 7 and c["bad_datagrams"] >= 2 and c["late_datagrams"] >= 2, what="faults counted")
        run.emu.inject("stop")
        wait_until(lambda: run.bridge.device_lost, what="controller lost")
        assert c["device_lost_events"] == 1 and run.bridge.health()["device_lost"] == 1
        assert run.bridge._q_cmd is None  # a returning controller is answered from its own position first
        run.emu.krl_q = run.emu.krl_q + 0.1  # KRL moved the arm while FRI was down
        run.emu.offset[:] = 0.0
        run.emu.inject("resume")
        n = c["answers"]
        wait_until(lambda: not run.bridge.device_lost and c["answers"] > n + 20, what="back")
        assert run.emu.stats()["bad_answers"] == 0
        np.testing.assert_allclose(run.emu.last_command, run.emu.krl_q, atol=1e-5)  # no jump back to the old command


# --- the bridge's own safety layer: the arm held clear of the floor and the platform (shared/safety.py) ---
def test_the_arm_commanded_into_its_platform_is_held_clear_and_may_back_away():
    """From home, shoulder (joint 2) down at 0.5 rad/s for 2 s would put the arm 0.15 m into the
    platform body; the bridge holds it before 2 mm, and lets the opposite command through."""
    with Running() as run:
        wait_until(lambda: run.emu.state == p.FriState.CMD, what="CMD mode")
        home = run.emu.q_msr.copy()
        qd = np.zeros(7)
        qd[1] = -0.5
        assert safety.body_clearance(home + 2.0 * qd) < -0.1  # where the command alone would take it
        run.command(qd, 2.0)
        held = run.emu.q_msr.copy()
        assert held[1] < home[1] - 0.1  # it did move a good way first
        clearance = safety.body_clearance(held)
        assert 0.0 <= clearance <= 0.03, clearance
        c = run.bridge.counters
        assert c["safety_arm_holds"] > 100 and run.bridge.reason == SAFETY_HOLD
        np.testing.assert_allclose(run.emu.last_command, held, atol=1e-4)  # the answer is the held position
        run.command(-qd, 0.3)  # backing away is let through
        assert run.emu.q_msr[1] > held[1] + 0.02
        assert run.bridge.health()["arm_guard"] == "on"
        print(f"arm guard: shoulder commanded into the platform, held {clearance * 1000:.1f} mm clear; "
              f"{c['safety_arm_holds']} held cycles")


def test_the_guard_can_be_switched_off():
    with Running(arm_guard=False) as run:
        wait_until(lambda: run.emu.state == p.FriState.CMD, what="CMD mode")
        home = run.emu.q_msr.copy()
        qd = np.zeros(7)
        qd[1] = -0.5
        run.command(qd, 1.2)
        assert safety.body_clearance(run.emu.q_msr) < 0.0 < safety.body_clearance(home)  # nothing stopped it
        assert run.bridge.counters["safety_arm_holds"] == 0 and run.bridge.health()["arm_guard"] == "off"
