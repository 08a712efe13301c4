"""`mobman hardware check` against the five device emulators, and against devices that are not there."""

from shared.cli import main as mobman


def test_every_emulated_device_answers(capsys):
    code = mobman(["hardware", "check", "--emulators"])
    out = capsys.readouterr().out
    assert code == 0, out
    rows = {line.split("  ")[0]: line for line in out.splitlines()[2:7]}
    assert set(rows) == {"Segway RMP200", "SICK LMS291", "KUKA LWR4 (FRI)", "camera", "Schunk PG70"}
    assert all(" yes " in row for row in rows.values()), out
    assert "LMS291;emulated" in rows["SICK LMS291"] and "MON, quality PERFECT" in rows["KUKA LWR4 (FRI)"]
    assert "320x240" in rows["camera"] and "not referenced" in rows["Schunk PG70"]
    assert "5 of 5 devices answered" in out


def test_absent_devices_are_reported_not_fatal(capsys, tmp_path):
    code = mobman(["hardware", "check", "--only", "pg70,lms,camera", "--can-interface", "virtual",
                   "--can-channel", "nobody-here", "--lms-port", str(tmp_path / "ttyNONE"),
                   "--camera-source", str(tmp_path / "none_%04d.png")])
    out = capsys.readouterr().out
    assert code == 1
    assert "0 of 3 devices answered" in out and "no GET_STATE answer" in out and "ttyNONE" in out
    assert out.count(" NO ") == 3


def test_unknown_device_is_a_usage_error(capsys):
    assert mobman(["hardware", "check", "--only", "rmp,laser"]) == 2
    assert "unknown device(s) laser" in capsys.readouterr().err
