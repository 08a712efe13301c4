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
