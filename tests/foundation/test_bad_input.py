"""Bad input, bounded: every bad `mobman run` value and oversized scenario is refused with exit 2 and one line."""

from __future__ import annotations

import subprocess
import sys

import pytest

from shared import cli
from shared.bus import BusSettings
from shared.exceptions import SettingsError
from shared.runtime import Settings
from shared.scenario import DEFAULT_SCENARIO, MAX_FILE_BYTES, MAX_ITEMS, ScenarioError, load_scenario
from tests.conftest import ROOT, free_port


def _bad_values(tmp_path) -> dict[str, list[str]]:
    a_file = tmp_path / "a-file"
    a_file.write_text("")
    return {
        "negative seed": ["--seed", "-1"],
        "seed beyond 32 bits": ["--seed", str(2**40)],
        "out in /proc": ["--out", "/proc/x"],
        "out below a file": ["--out", str(a_file / "sub")],
        "negative max-wall": ["--max-wall", "-5"],
        "empty scenario": ["--scenario", ""],
        "missing scenario": ["--scenario", str(tmp_path / "none.toml")],
        "tcp or tls only": ["--listen", "udp/127.0.0.1:1"],
        "port out of range": ["--listen", "tcp/127.0.0.1:70000"],
        "missing zenoh config": ["--zenoh-config", str(tmp_path / "none.json5")],
        "secure with a zenoh config": ["--secure", "--zenoh-config", str(a_file)],
        "secure over plain tcp": ["--secure"],  # the --listen above is tcp/
    }


def test_every_bad_run_value_exits_2_with_one_line(tmp_path, capsys):
    for what, argv in _bad_values(tmp_path).items():
        out = ["--out", str(tmp_path / "out")] if "--out" not in argv else []
        code = cli.main(["run", "--listen", f"tcp/127.0.0.1:{free_port()}", *out, *argv])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2, what
        assert len(err) == 1 and err[0].startswith("mobman run: "), (what, err)
        assert "Traceback" not in err[0]
        assert not (tmp_path / "out" / "metrics.json").exists()


def test_a_bad_value_from_the_real_command_is_one_line_and_exit_2(tmp_path):
    res = subprocess.run([sys.executable, "-m", "shared.cli", "run", "--seed", "-1", "--out", str(tmp_path / "o"),
                          "--listen", f"tcp/127.0.0.1:{free_port()}"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stderr.strip() == "mobman run: --seed -1: expected an integer in [0, 4294967295]"
    assert res.stdout == ""


def test_a_service_refuses_a_negative_seed():
    with pytest.raises(SettingsError, match="seed -1"):
        Settings(name="x", bus=BusSettings(), seed=-1)


def test_scenario_limits_name_the_limit(tmp_path):
    text = DEFAULT_SCENARIO.read_text()
    many = tmp_path / "many.toml"
    box = "\n[[obstacles]]\nshape = \"circle\"\ncenter = [7.5, 5.5]\nradius = 0.05\nheight = 0.3\n"
    many.write_text(text + box * (MAX_ITEMS["obstacles"] + 1))
    with pytest.raises(ScenarioError, match=f"more than the limit of {MAX_ITEMS['obstacles']}"):
        load_scenario(many)
    big = tmp_path / "big.toml"
    big.write_text(text + "#" * MAX_FILE_BYTES)
    with pytest.raises(ScenarioError, match=f"limit of {MAX_FILE_BYTES} bytes"):
        load_scenario(big)
    with pytest.raises(ScenarioError, match="empty path"):
        load_scenario("")


def test_listen_endpoints_and_the_non_loopback_warning():
    from shared.commands.run import _endpoint_port, _loopback

    assert _endpoint_port("tls/127.0.0.1:7447") == ("127.0.0.1", 7447)
    assert _endpoint_port("tcp/[::1]:7447") == ("::1", 7447)
    assert _loopback("127.0.0.1") and _loopback("::1") and _loopback("localhost")
    assert not _loopback("0.0.0.0") and not _loopback("192.168.1.4")
