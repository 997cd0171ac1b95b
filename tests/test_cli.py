"""The command line: exit codes and one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from roboloc.cli import EXIT_CONFIG, EXIT_DATA, main


def _config(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "ekf.yaml"
    path.write_text(text)
    return path


GOOD = """
frequency: 30
odom0: /odom
odom0_config: [false, false, false, false, false, false,
               true, true, false, false, false, true,
               false, false, false]
"""


def test_misspelled_key_is_a_config_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _config(tmp_path, GOOD + "odom0_mahal_threshold: 3\n")
    assert main(["run", str(cfg), "--bag", str(tmp_path / "x.bag")]) == EXIT_CONFIG
    err = capsys.readouterr().err
    assert "odom0_mahal_threshold" in err and "Did you mean" in err
    assert "Traceback" not in err


def test_missing_bag_is_a_data_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = _config(tmp_path, GOOD)
    assert main(["run", str(cfg), "--bag", str(tmp_path / "missing.bag")]) == EXIT_DATA
    err = capsys.readouterr().err
    assert "missing.bag" in err and err.count("\n") == 1


def test_not_a_bag_is_a_data_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = _config(tmp_path, GOOD)
    fake = tmp_path / "fake.bag"
    fake.write_text("this is not a bag\n")
    assert main(["run", str(cfg), "--bag", str(fake)]) == EXIT_DATA
    assert "fake.bag" in capsys.readouterr().err


def test_bad_static_tf_is_a_config_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _config(tmp_path, GOOD)
    code = main(["run", str(cfg), "--bag", "x.bag", "--static-tf", "1 2 3 base_link"])
    assert code == EXIT_CONFIG
    assert "--static-tf" in capsys.readouterr().err


def test_debug_shows_traceback(tmp_path: Path) -> None:
    cfg = _config(tmp_path, GOOD + "odom0_mahal_threshold: 3\n")
    with pytest.raises(ValueError, match="odom0_mahal_threshold"):
        main(["run", str(cfg), "--bag", "x.bag", "--debug"])


def test_topic_absent_from_log(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], peer_data: Path
) -> None:
    cfg = _config(tmp_path, GOOD)
    assert main(["run", str(cfg), "--bag", str(peer_data / "test2.bag")]) == EXIT_DATA
    err = capsys.readouterr().err
    assert "'/odom'" in err and "/jackal_velocity_controller/odom" in err


def test_missing_output_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = _config(tmp_path, GOOD)
    out = tmp_path / "nope" / "out.tum"
    assert main(["run", str(cfg), "--bag", "x.bag", "--output", str(out)]) == EXIT_DATA
    assert "does not exist" in capsys.readouterr().err


def test_warmup_runs_every_filter(capsys: pytest.CaptureFixture[str]) -> None:
    from roboloc.commands.warmup import FILTERS

    assert main(["warmup"]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert [line.split(":")[0] for line in lines[:-1]] == list(FILTERS)
    assert all(int(line.split()[-2]) > 500 for line in lines[:-1])  # measurements fused
    assert lines[-1].startswith("kernels compiled and cached in ")
    assert "dropped" not in captured.err  # every sensor of the warm-up is used
    assert main(["warmup", "--quiet"]) == 0
    assert capsys.readouterr().out == ""
