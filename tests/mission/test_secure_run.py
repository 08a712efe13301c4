"""`mobman run --secure`: the default mission under TLS + access control with throw-away certificates.

One real run (router on tls/ only with the generated ACL, six processes each with its own
certificate). While it runs, strangers try to join: a plain tcp/ client, a TLS client without a
certificate, one whose certificate (CN platform_control) comes from another CA: none connects.
The run's exported read-only identity joins and hears the clock, and the wheel commands it publishes at
the schema's maximum never reach the robot: the router refuses it before any service's
authority check would have to count it. The run sets a parameter at a tick (``--params``): only the
``operator`` identity may, and the run's own session holds it for that.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
import uuid

import pytest
import zenoh

from shared import keys, messages, secure
from shared.bus import Bus, BusSettings
from tests.conftest import ROOT, free_port, wait_until

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _open(config: dict | None, endpoint: str) -> zenoh.Session:
    conf = zenoh.Config.from_json5(json.dumps(config)) if config else zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def _refused(config: dict | None, endpoint: str) -> bool:
    try:
        session = _open(config, endpoint)
    except zenoh.ZError:
        return True
    session.close()
    return False


def test_a_secure_run_succeeds_and_strangers_cannot_connect(tmp_path):
    port, robot = free_port(), "sec" + uuid.uuid4().hex[:8]
    endpoint = f"tls/127.0.0.1:{port}"
    out = tmp_path / "out"
    params = tmp_path / "params.toml"
    params.write_text('[[at]]\ntick = 600\nservice = "platform_control"\nset = { v_max = 0.5 }\n')
    argv = [sys.executable, "-m", "shared.cli", "run", "--secure", "--out", str(out), "--listen", endpoint,
            "--robot", robot, "--quiet", "--params", str(params)]
    run = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stop = threading.Event()
    heard: list[str] = []
    sent = {"n": 0}
    try:
        join = out / "secure" / "monitor.json5"
        wait_until(join.is_file, timeout=120, interval=0.1, what="the run's read-only identity exported")
        time.sleep(0.2)  # written whole before the banner, but give the key file a moment on a loaded disk
        ca = str(out / "secure" / "ca.pem")
        assert _refused(None, f"tcp/127.0.0.1:{port}"), "a plain tcp/ client connected"
        no_cert = {"transport": {"link": {"protocols": ["tls"], "tls": {"root_ca_certificate": ca, "enable_mtls": True}}}}
        assert _refused(no_cert, endpoint), "a TLS client without a certificate connected"
        rogue = secure.Authority("rogue CA").write_identity(tmp_path / "rogue", "platform_control")
        other_ca = {"transport": {"link": {"protocols": ["tls"], "tls": {
            "root_ca_certificate": ca, "connect_certificate": str(rogue / "cert.pem"),
            "connect_private_key": str(rogue / "key.pem"), "enable_mtls": True}}}}
        assert _refused(other_ca, endpoint), "a certificate of another CA was accepted"

        settings = BusSettings(robot=robot, mode="client", connect=[endpoint], config_file=str(join))
        with Bus(settings, name="stranger") as monitor:  # the positive control: the run's own CA and identity
            monitor.subscribe(keys.CLOCK, lambda _k, msg: heard.append(msg["tick"]))
            u = messages.WHEEL_SPEED_MAX * 0.999

            def push():
                while not stop.wait(0.05):
                    tick = heard[-1] if heard else 0
                    monitor.publish(keys.CMD_WHEELS, {"u_left": u, "u_right": u}, stamp=tick * 0.05, tick=tick)
                    sent["n"] += 1
            pusher = threading.Thread(target=push, daemon=True)
            pusher.start()
            stdout, stderr = run.communicate(timeout=900)
            stop.set()
            pusher.join(2.0)
    finally:
        stop.set()
        if run.poll() is None:
            run.kill()
            run.wait(10)
    assert run.returncode == 0, stdout + stderr
    assert "router on tls/" in stdout and "secure: TLS only" in stdout, stdout
    m = json.loads((out / "metrics.json").read_text())
    assert m["success"] and m["ended_by"] == "done" and m["collisions"] == 0
    assert [(c["service"], c["tick"], c["changes"]["v_max"]["new"]) for c in m["param_changes"]] == [("platform_control", 600, 0.5)]
    assert heard, "the read-only identity never heard the clock: the refusals above prove nothing"
    assert sent["n"] > 100, sent
    # refused at the router: the simulator never even saw the monitor's wheel commands to count them
    assert m["authority"]["unauthorised_total"] == 0, m["authority"]
    assert m["safety"] == {"platform_slowdowns": 0, "arm_holds": 0}
    print(f"secure run: sim {m['sim_time_s']:.1f} s in {m['wall_time_s']:.1f} s wall; clock heard {len(heard)} times "
          f"by the read-only identity; {sent['n']} cmd/wheels from it refused by the router")
