"""roboloc batch: local cluster, a real scheduler with two workers, bad logs, a killed worker."""

from __future__ import annotations

import csv
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import pytest

from roboloc.cli import main
from roboloc.errors import ConfigError
from roboloc.fleet import BatchResult, batch
from roboloc.fleet.batch import match_references

from .conftest import CONFIG, Cluster


def _figures(result: BatchResult) -> dict[str, tuple[object, ...]]:
    return {
        r.name: (r.ate_rmse_m, r.final_error_m, r.nees_position_mean, r.final_x_m, r.final_y_m,
                 r.estimates, json.dumps(r.topics, sort_keys=True))
        for r in result.rows
    }  # fmt: skip


@pytest.fixture(scope="module")
def local_run(fleet_logs: list[Path], tmp_path_factory: pytest.TempPathFactory) -> BatchResult:
    out = tmp_path_factory.mktemp("batch_local")
    return batch(
        CONFIG,
        [str(p) for p in fleet_logs],
        out_dir=out,
        references=str(fleet_logs[0].parent / "*.bag"),
        workers=2,
        progress=False,
    )


def test_local_batch_scores_every_log_and_writes_the_summaries(local_run: BatchResult) -> None:
    rows = local_run.rows
    assert [r.name for r in rows] == ["log1", "log2", "log3", "log4"]
    assert all(r.ok for r in rows), [r.error for r in rows]
    for r in rows:
        assert r.ate_rmse_m is not None and 0.0 < r.ate_rmse_m < 1.0
        assert r.nees_position_mean is not None and r.nees_position_mean > 0.0
        assert r.topics["/wheel/odom"]["read"] == r.topics["/wheel/odom"]["fused"] > 0
        assert r.output is not None and Path(r.output).stat().st_size > 0
    with local_run.summary_csv.open() as f:
        table = list(csv.DictReader(f))
    assert [row["name"] for row in table] == ["log1", "log2", "log3", "log4"]
    assert float(table[0]["ate_rmse_m"]) == pytest.approx(rows[0].ate_rmse_m)
    assert int(table[1]["/gps/pose read"]) == rows[1].topics["/gps/pose"]["read"]
    document = json.loads(local_run.summary_json.read_text())
    assert document["failed"] == 0 and len(document["rows"]) == 4
    page = local_run.summary_html.read_text()
    assert "sortBy" in page and page.count("data:image/png;base64,") == 4


def test_the_summaries_hold_the_innovation_figures_the_tune_objective_uses(
    fleet_logs: list[Path], local_run: BatchResult
) -> None:
    from roboloc.fleet.tune import score_log

    row = local_run.rows[0]
    # the same figures as a tune trial without a reference scores this log by
    scored = score_log(CONFIG.read_text(), suffix=".yaml", node=None, log=str(fleet_logs[0]),
                       reference=None)  # fmt: skip
    assert scored.consistency is not None and scored.prediction is not None
    assert row.nis_consistency == pytest.approx(scored.consistency, rel=1e-12)
    assert row.prediction_log_rms == pytest.approx(scored.prediction, rel=1e-12)
    assert set(row.nis_per_dof) == set(row.prediction_error) == set(row.topics)
    assert set(row.prediction_error["/gps/pose"]) == {"0", "1"}  # x, y; z is pinned in 2D
    with local_run.summary_csv.open() as f:
        table = list(csv.DictReader(f))
    assert float(table[0]["nis_consistency"]) == pytest.approx(scored.consistency)
    assert float(table[0]["prediction_log_rms"]) == pytest.approx(scored.prediction)
    assert float(table[0]["/wheel/odom nis_per_dof"]) == pytest.approx(
        row.nis_per_dof["/wheel/odom"]
    )
    assert float(table[0]["/gps/pose rms_innovation y"]) == pytest.approx(
        row.prediction_error["/gps/pose"]["1"]
    )
    assert "/wheel/odom rms_innovation vx" in table[0]
    document = json.loads(local_run.summary_json.read_text())
    first = document["rows"][0]
    assert first["prediction_error"]["/gps/pose"]["0"] == pytest.approx(
        row.prediction_error["/gps/pose"]["0"]
    )
    assert first["nis_consistency"] == pytest.approx(scored.consistency)


def test_scheduler_with_two_workers_gives_the_local_results(
    fleet_logs: list[Path], local_run: BatchResult, dask_cluster: Cluster, tmp_path: Path
) -> None:
    code = main(["batch", str(CONFIG), *map(str, fleet_logs), "--out", str(tmp_path),
                 "--references", str(fleet_logs[0].parent / "*.bag"),
                 "--scheduler", dask_cluster.address, "--quiet"])  # fmt: skip
    assert code == 0
    document = json.loads((tmp_path / "summary.json").read_text())
    remote = {
        r["name"]: (r["ate_rmse_m"], r["final_error_m"], r["nees_position_mean"], r["final_x_m"],
                    r["final_y_m"], r["estimates"], json.dumps(r["topics"], sort_keys=True))
        for r in document["rows"]
    }  # fmt: skip
    assert remote == _figures(local_run)
    assert len({r["worker"] for r in document["rows"]}) == 2  # both workers took tasks


def test_a_worker_killed_mid_run_has_its_task_rerun(
    fleet_logs: list[Path], local_run: BatchResult, dask_cluster: Cluster, tmp_path: Path
) -> None:
    from distributed import Client

    done: list[BatchResult] = []
    thread = threading.Thread(
        target=lambda: done.append(
            batch(
                CONFIG,
                [str(p) for p in fleet_logs],
                out_dir=tmp_path,
                references=str(fleet_logs[0].parent / "*.bag"),
                scheduler=dask_cluster.address,
                progress=False,
            )
        )
    )
    thread.start()
    killed = None
    with Client(dask_cluster.address, timeout="60s") as client:  # type: ignore[no-untyped-call]
        pids = client.run(os.getpid)  # worker address -> its process id
        deadline = time.monotonic() + 120
        while killed is None and time.monotonic() < deadline:
            for address, keys in client.processing().items():
                if any("roboloc-batch" in str(k) for k in keys) and address in pids:
                    killed = int(pids[address])
                    break
            time.sleep(0.05)
    assert killed in {w.pid for w in dask_cluster.workers}
    os.kill(killed, signal.SIGKILL)
    thread.join(timeout=600)
    assert not thread.is_alive() and done
    result = done[0]
    assert all(r.ok for r in result.rows), [r.error for r in result.rows]
    assert _figures(result) == _figures(local_run)
    survivor = next(w for w in dask_cluster.workers if w.pid != killed)
    assert survivor.poll() is None


def test_bad_logs_get_error_rows_and_a_nonzero_exit(
    fleet_logs: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    truncated = tmp_path / "cut.bag"
    data = fleet_logs[0].read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    other = tmp_path / "other.yaml"
    other.write_text(CONFIG.read_text().replace("/wheel/odom", "/wheels/odometry"))
    out = tmp_path / "out"
    code = main(["batch", str(CONFIG), str(fleet_logs[1]), str(tmp_path / "missing.bag"),
                 str(truncated), "--out", str(out), "--workers", "1", "--quiet"])  # fmt: skip
    assert code == 3
    rows = {r["name"]: r for r in json.loads((out / "summary.json").read_text())["rows"]}
    assert rows["log2"]["ok"] and rows["log2"]["topics"]["/wheel/odom"]["fused"] > 0
    assert not rows["missing"]["ok"] and "does not exist" in rows["missing"]["error"]
    assert not rows["cut"]["ok"] and rows["cut"]["error_kind"] in ("damaged", "data")
    assert "cut" in capsys.readouterr().err
    # a configuration whose topic the log lacks: that log's row says so
    code = main(["batch", str(other), str(fleet_logs[1]), "--out", str(tmp_path / "o2"),
                 "--workers", "1", "--quiet"])  # fmt: skip
    assert code == 3
    row = json.loads((tmp_path / "o2" / "summary.json").read_text())["rows"][0]
    assert "/wheels/odometry" in row["error"] and row["error_kind"] == "data"


def test_an_invalid_configuration_fails_before_any_task(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("ekf:\n  ros__parameters:\n    frequency: -3.0\n    odom0: /odom\n")
    assert main(["batch", str(bad), "x.bag", "--out", str(tmp_path / "o"), "--quiet"]) == 2


def test_both_reference_options_or_a_missing_folder_are_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="exclude each other"):
        match_references(["a.bag"], reference_dir=tmp_path, references="*.tum")
    with pytest.raises(ConfigError, match="'reference_dir' parameter must be a folder"):
        match_references(["a.bag"], reference_dir=tmp_path / "nope")
    (tmp_path / "a.tum").write_text("")
    (tmp_path / "a.csv").write_text("")
    assert match_references(["logs/a.bag", "b.bag"], reference_dir=tmp_path) == {
        "logs/a.bag": str(tmp_path / "a.tum")
    }


def test_without_the_extra_the_error_names_it(monkeypatch: pytest.MonkeyPatch) -> None:
    from roboloc.fleet._engine import fleet_client

    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ConfigError, match=r"pip install 'roboloc\[fleet\]'"):  # noqa: SIM117
        with fleet_client(workers=1):
            pass


def test_smooth_rts_runs_roboloc_smooth_on_each_log(
    fleet_logs: list[Path], local_run: BatchResult, tmp_path: Path
) -> None:
    refs = str(fleet_logs[0].parent / "*.bag")
    result = batch(CONFIG, [str(fleet_logs[0])], out_dir=tmp_path, smooth="rts", workers=1,
                   references=refs, progress=False, plots=False)  # fmt: skip
    (row,) = result.rows
    assert row.ok and row.ate_rmse_m is not None and row.plot is None
    # the smoother sees the whole log: a different (here smaller) error than the filter's
    assert row.ate_rmse_m < local_run.rows[0].ate_rmse_m  # type: ignore[operator]
    with pytest.raises(ConfigError, match="'smooth' parameter must be one of"):
        batch(CONFIG, [str(fleet_logs[0])], out_dir=tmp_path, smooth="ukf", progress=False)


def test_the_largest_logs_get_the_highest_priority(tmp_path: Path) -> None:
    from roboloc.fleet.batch import LogJob, _sizes

    folder = tmp_path / "bagdir"
    folder.mkdir()
    (folder / "a.db3").write_bytes(b"x" * 500)
    (folder / "metadata.yaml").write_bytes(b"x" * 10)
    files = {"small.bag": 100, "large.bag": 900}
    for name, size in files.items():
        (tmp_path / name).write_bytes(b"x" * size)
    logs = [tmp_path / "small.bag", tmp_path / "missing.bag", folder, tmp_path / "large.bag"]
    jobs = [LogJob(log=str(p), name=p.stem, out_dir=str(tmp_path)) for p in logs]
    # sizes 100, 0 (missing), 510 (a bag folder's files), 900
    assert _sizes(jobs) == [1, 0, 2, 3]
