"""roboloc tune: the SPEC, the YAML written back in place, and a short seeded search."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from roboloc.cli import main
from roboloc.config import load_filter_config
from roboloc.errors import ConfigError
from roboloc.fleet._spec import edit_yaml_text, parse_spec

from .conftest import CONFIG

PNC = "process_noise_covariance"
LAUNCH = """<launch>
  <node pkg="robot_localization" type="ekf_localization_node" name="ekf">
    <param name="two_d_mode" value="true"/>
    <param name="odom0" value="/wheel/odom"/>
    <rosparam param="odom0_config">[false, false, false, false, false, false,
                                    true, true, false, false, false, true,
                                    false, false, false]</rosparam>
  </node>
</launch>
"""


def test_an_unknown_name_is_a_config_error_naming_the_closest_valid_one() -> None:
    config = load_filter_config(CONFIG)
    with pytest.raises(ConfigError, match=r"'process_noise_covariance\.vyaw'"):
        parse_spec(f"{PNC}.vyw", config)
    with pytest.raises(ConfigError, match=r"closest valid name is 'pose0_rejection_threshold'"):
        parse_spec("pose0_rejection_treshold", config)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        (f"{PNC}.vx=1:", "LOW:HIGH numbers"),
        (f"{PNC}.vx=0:1", "must be 0 < LOW < HIGH"),
        (f"{PNC}.vx=0.1", "LOW:HIGH"),
        (f"{PNC}.vx=a:1", "LOW:HIGH numbers"),
        (f"{PNC}.vx=2:1", "must be 0 < LOW < HIGH"),
        (f"{PNC}.vx,{PNC}.vx", "given once"),
        ("odom0_twist_rejection_threshold", "must have a range"),
        ("", "at least one parameter"),
    ],
)
def test_bad_specs_are_config_errors(spec: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_spec(spec, load_filter_config(CONFIG))


def test_a_name_without_a_range_spans_a_tenth_to_ten_times_its_value() -> None:
    (vx, gate) = parse_spec(
        [f"{PNC}.vx", "pose0_rejection_threshold=1:30"], load_filter_config(CONFIG)
    )
    assert (vx.low, vx.start, vx.high) == pytest.approx((0.0025, 0.025, 0.25))
    assert (gate.low, gate.start, gate.high) == (1.0, 4.0, 30.0)


def test_a_sensor_covariance_scale_is_searched_and_written_back(tmp_path: Path) -> None:
    config = load_filter_config(CONFIG)
    (odom, fix) = parse_spec("odom0_covariance_scale,pose0_covariance_scale=0.5:4", config)
    assert (odom.low, odom.start, odom.high) == pytest.approx((0.1, 1.0, 10.0))
    assert (fix.low, fix.start, fix.high) == (0.5, 1.0, 4.0)
    with pytest.raises(ConfigError, match="closest valid name is 'imu0_covariance_scale'"):
        parse_spec("imu0_covariance_scal", config)
    text = CONFIG.read_text()
    out = edit_yaml_text(text, {"odom0_covariance_scale": 3.5}, config, source=str(CONFIG))
    assert out.splitlines()[:-1] == text.splitlines()
    assert out.splitlines()[-1] == "    odom0_covariance_scale: 3.5"
    path = tmp_path / "scaled.yaml"
    path.write_text(out)
    tuned = {s.name: s.covariance_scale for s in load_filter_config(path).sensors}
    assert tuned == {"odom0": 3.5, "imu0": 1.0, "pose0": 1.0}
    # a second write changes the value in place
    again = edit_yaml_text(out, {"odom0_covariance_scale": 0.25}, load_filter_config(path),
                           source=str(path))  # fmt: skip
    assert again.splitlines()[-1] == "    odom0_covariance_scale: 0.25"
    assert len(again.splitlines()) == len(out.splitlines())


def test_the_tuned_yaml_changes_only_the_tuned_values(tmp_path: Path) -> None:
    text = CONFIG.read_text()
    config = load_filter_config(CONFIG)
    values = {f"{PNC}.vx": 0.0123, f"{PNC}.yaw": 1.5e-5, "pose0_rejection_threshold": 7.25,
              "odom0_twist_rejection_threshold": 9.0}  # fmt: skip
    out = edit_yaml_text(text, values, config, source=str(CONFIG))
    before, after = text.splitlines(), out.splitlines()
    changed = [(a, b) for a, b in zip(before, after, strict=False) if a != b]
    # the process noise list's first line (yaw and vx), the gate; one line added
    assert len(after) == len(before) + 1
    assert len(changed) == 2
    assert (
        "    process_noise_covariance: [0.05, 0.05, 0.06, 0.03, 0.03, 1.5e-05, 0.0123, 0.025, "
        "0.04," in after
    )
    assert "    pose0_rejection_threshold: 7.25" in after
    assert after[-1] == "    odom0_twist_rejection_threshold: 9.0"
    assert all(line in after for line in before if line.lstrip().startswith("#"))
    path = tmp_path / "tuned.yaml"
    path.write_text(out)
    tuned = load_filter_config(path)
    Q = tuned.process_noise_covariance
    assert Q[6, 6] == 0.0123 and Q[5, 5] == 1.5e-5 and Q[0, 0] == 0.05
    pose0 = next(s for s in tuned.sensors if s.name == "pose0")
    odom0 = next(s for s in tuned.sensors if s.name == "odom0")
    assert pose0.pose_rejection_threshold == 7.25 and odom0.twist_rejection_threshold == 9.0


def test_a_full_matrix_and_a_missing_list_are_written_too(tmp_path: Path) -> None:
    data = yaml.safe_load(CONFIG.read_text())
    params = data["ekf_filter_node"]["ros__parameters"]
    diag = params.pop(PNC)
    full = [diag[i // 15] if i % 16 == 0 else 0.0 for i in range(225)]
    for name, body in (("full", {**params, PNC: full}), ("none", params)):
        source = tmp_path / f"{name}.yaml"
        source.write_text(yaml.safe_dump({"ekf_filter_node": {"ros__parameters": body}}))
        config = load_filter_config(source)
        out = edit_yaml_text(source.read_text(), {f"{PNC}.vyaw": 0.5}, config, source=name)
        target = tmp_path / f"{name}_tuned.yaml"
        target.write_text(out)
        Q = load_filter_config(target).process_noise_covariance
        assert Q[11, 11] == 0.5 and Q[0, 0] == pytest.approx(config.process_noise_covariance[0, 0])


def test_tune_searches_writes_the_best_and_scores_the_held_out_log(
    fleet_logs: list[Path], tmp_path: Path
) -> None:
    output = tmp_path / "tuned.yaml"
    logs = [str(p) for p in fleet_logs[:3]]
    code = main(["tune", str(CONFIG), "--bag", *logs, "--reference", *logs,
                 "--params", f"{PNC}.x=0.001:1,{PNC}.vx=0.001:1", "--trials", "4",
                 "--holdout", "1", "--seed", "3", "--workers", "2", "--output", str(output),
                 "--quiet"])  # fmt: skip
    assert code == 0
    report = json.loads(output.with_suffix(".report.json").read_text())
    assert len(report["objectives"]) == 4
    assert report["start_objective"] == report["objectives"][0]  # the original goes first
    assert report["best_objective"] == min(v for v in report["objectives"] if v is not None)
    assert report["best_objective"] <= report["start_objective"]
    assert report["holdout_logs"] == logs[2:]
    assert report["holdout_original"] > 0 and report["holdout_tuned"] > 0
    tuned = load_filter_config(output).process_noise_covariance
    assert tuned[6, 6] == pytest.approx(report["best_values"][f"{PNC}.vx"], rel=1e-5)
    assert output.with_suffix(".report.png").stat().st_size > 0


def test_an_unset_threshold_has_the_original_scored_on_its_own(
    fleet_logs: list[Path], tmp_path: Path
) -> None:
    from roboloc.fleet import tune
    from roboloc.fleet.tune import score_log

    log = str(fleet_logs[0])
    # the file sets no twist gate (inf): no trial can hold the original value
    result = tune(CONFIG, [log], references=[log], params="odom0_twist_rejection_threshold=2:30",
                  trials=1, output=tmp_path / "t.yaml", workers=1, progress=False)  # fmt: skip
    original = score_log(CONFIG.read_text(), suffix=".yaml", node=None, log=log, reference=log)
    assert result.start_objective == pytest.approx(original.score, rel=1e-12)
    assert result.objectives[0] is not None
    # the one trial is the start with the unset gate at its range's loosest end
    assert result.best_values["odom0_twist_rejection_threshold"] == pytest.approx(30.0)
    report = json.loads(result.report.read_text())
    assert report["parameters"][0]["start"] is None  # inf: not a number in the report


def test_a_launch_xml_that_roboloc_run_reads_is_refused_naming_the_formats(
    tmp_path: Path,
) -> None:
    launch = tmp_path / "ekf.launch"
    launch.write_text(LAUNCH)
    assert load_filter_config(launch).sensors[0].name == "odom0"  # roboloc run reads it
    out = tmp_path / "o.yaml"
    code = main(["tune", str(launch), "--bag", "a.bag", "--params", f"{PNC}.vx",
                 "--trials", "1", "--output", str(out)])  # fmt: skip
    assert code == 2 and not out.exists()
    from roboloc.fleet import tune

    with pytest.raises(ConfigError, match="launch XML file is read by roboloc run but not edited"):
        tune(launch, ["a.bag"], params=f"{PNC}.vx", trials=1, output=out)


def test_tune_refuses_a_launch_file_and_a_bad_holdout(tmp_path: Path) -> None:
    launch = tmp_path / "ekf.launch"
    launch.write_text("<launch/>")
    with pytest.raises(ConfigError, match=r"must be a YAML parameter file .*\.yaml / \.yml"):
        from roboloc.fleet import tune

        tune(launch, ["a.bag"], params="x", trials=1, output=tmp_path / "o.yaml")
    out = str(tmp_path / "o.yaml")
    code = main(["tune", str(CONFIG), "--bag", "a.bag", "--params", f"{PNC}.vx",
                 "--trials", "1", "--holdout", "1", "--output", out])  # fmt: skip
    assert code == 2


def test_without_a_reference_the_score_adds_the_prediction_error(fleet_logs: list[Path]) -> None:
    from roboloc.eval.nis import OutcomeCollector
    from roboloc.fleet.tune import prediction_term, score_log
    from roboloc.localize.runner import run_log

    text = CONFIG.read_text()
    log = str(fleet_logs[0])
    scored = score_log(text, suffix=".yaml", node=None, log=log, reference=None)
    assert not scored.error and scored.ate_rmse_m is None
    assert scored.consistency is not None and scored.prediction is not None
    assert scored.score == pytest.approx(scored.consistency + scored.prediction)
    config = load_filter_config(CONFIG)
    collector = OutcomeCollector(pinned=config.pinned_state_indices)
    run_log(config, log, on_outcome=collector)
    error = collector.prediction_error()
    # every sensor of the simulated robot has innovations: wheel speeds, IMU, fixes
    assert set(error) == {"/wheel/odom", "/imu/data", "/gps/pose"}
    assert set(error["/gps/pose"]) == {"0", "1"}  # x, y (z is pinned in two_d_mode)
    assert 0.1 < error["/gps/pose"]["0"] < 2.0  # the fixes' 0.5 m noise, and the filter's
    assert scored.prediction == pytest.approx(prediction_term(error))
    # a worse process noise predicts the fixes worse
    worse = text.replace(
        "process_noise_covariance: [0.05, 0.05,", "process_noise_covariance: [5.0, 5.0,"
    )
    assert worse != text
    bad = score_log(worse, suffix=".yaml", node=None, log=log, reference=None)
    assert bad.prediction is not None and bad.prediction > scored.prediction
