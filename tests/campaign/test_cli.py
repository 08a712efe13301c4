"""`mobman campaign` refuses bad input with exit code 2 and says why."""

from __future__ import annotations

from shared.cli import main


def test_generate_refuses_a_non_positive_count_or_max_time(tmp_path, capsys):
    assert main(["campaign", "generate", "--n", "0", "--seed", "1", "--out", str(tmp_path)]) == 2
    assert "--n must be >= 1" in capsys.readouterr().err
    assert main(["campaign", "generate", "--n", "1", "--seed", "1", "--out", str(tmp_path), "--max-time", "0"]) == 2
    assert not (tmp_path / "scenarios").exists()


def test_generate_writes_the_files_it_names(tmp_path, capsys):
    assert main(["campaign", "generate", "--n", "2", "--seed", "3", "--profile", "crowd", "--out", str(tmp_path)]) == 0
    assert "2 crowd scenarios (seed 3)" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "scenarios").iterdir()) == ["crowd-s3-0000.toml", "crowd-s3-0001.toml"]
    assert main(["campaign", "generate", "--n", "1", "--first", "2", "--seed", "3", "--profile", "crowd", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "scenarios" / "crowd-s3-0002.toml").is_file()


def test_run_and_report_refuse_a_folder_without_scenarios_or_runs(tmp_path, capsys):
    assert main(["campaign", "run", str(tmp_path)]) == 2
    assert "holds no scenario" in capsys.readouterr().err
    assert main(["campaign", "generate", "--n", "1", "--seed", "1", "--out", str(tmp_path)]) == 0
    assert main(["campaign", "report", str(tmp_path)]) == 2
    assert "no finished case" in capsys.readouterr().err
    assert main(["campaign", "run", str(tmp_path), "--jobs", "0"]) == 2
    assert main(["campaign", "run", str(tmp_path), "--ports", "80-90"]) == 2


def test_a_case_without_a_free_port_is_reported_and_left_for_resume(tmp_path, capsys):
    """The only allowed port is taken: the case is not run, the campaign goes on and says so."""
    import socket

    assert main(["campaign", "generate", "--n", "1", "--seed", "1", "--out", str(tmp_path)]) == 0
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(["campaign", "run", str(tmp_path), "--ports", f"{port}-{port}"]) == 0
    out = capsys.readouterr().out
    assert "not run: CampaignError: no free port" in out
    assert "0/1 succeeded (0 run now" in out
    assert not (tmp_path / "runs" / "household-s1-0000" / "case.json").exists()
