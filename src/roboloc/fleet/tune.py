"""``tune``: search noise parameters over logs with optuna, the trials evaluated on Dask.

Every trial is a configuration file: the input's text with the trial's values written in
(:func:`~roboloc.fleet._spec.edit_yaml_text`), loaded by the same loader as ``roboloc run``
and run over each log by :func:`~roboloc.fleet.batch.run_and_score`, one Dask task per
(trial, log).  optuna's TPE sampler (seeded) asks for as many trials at a time as the cluster
has worker threads, with the constant liar so that those differ; each is told its score when
all its logs are done.  The tuned file is the best trial's text, so what was scored is what
is written.

Objective (lower is better; docs/fleet.md): with references, the mean ATE RMSE (m) over the
logs; without, over the logs the mean of two terms from the innovations alone: the mean over
sensors (topics) of ``|ln(mean NIS per degree of freedom)|`` -- 0 when every sensor's
innovations are as large as the filter expects -- plus :func:`prediction_term`, the mean
``ln`` of the RMS one-step prediction error per measured variable (both in
:mod:`roboloc.fleet._objective`, which ``roboloc batch``'s summary uses too).
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from roboloc.config import FilterConfig, load_filter_config
from roboloc.errors import ConfigError, DataError, RobolocError
from roboloc.eval import read_trajectory

from ._engine import ProgressBar, fleet_client, import_optuna
from ._objective import consistency_term, prediction_term
from ._spec import TunedParameter, edit_yaml_text, is_yaml_file, parse_spec
from .batch import DEFAULT_REFERENCE_TOPIC, run_and_score

__all__ = ["LogScore", "TuneResult", "prediction_term", "score_log", "tune"]


@dataclass(frozen=True, kw_only=True)
class LogScore:
    """One log's score under one configuration (``error`` set: the run failed)."""

    log: str
    score: float
    ate_rmse_m: float | None = None
    consistency: float | None = None
    prediction: float | None = None
    error: str = ""


@dataclass(frozen=True, kw_only=True)
class TuneResult:
    """The search and its outcome: best values, every trial's objective, importances and the
    held-out logs' scores of the original and tuned configurations."""

    parameters: tuple[TunedParameter, ...]
    best_values: Mapping[str, float]
    best_objective: float
    start_objective: float | None
    objectives: tuple[float | None, ...]
    importances: Mapping[str, float]
    tune_logs: tuple[str, ...]
    holdout_logs: tuple[str, ...]
    holdout_original: float | None
    holdout_tuned: float | None
    objective_kind: str
    output: Path
    report: Path
    wall_s: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "objective": self.objective_kind,
            "parameters": [
                {"name": p.name, "low": p.low, "high": p.high, "start": _finite(p.start)}
                for p in self.parameters
            ],
            "best_values": dict(self.best_values),
            "best_objective": self.best_objective,
            "start_objective": self.start_objective,
            "objectives": list(self.objectives),
            "importances": dict(self.importances),
            "tune_logs": list(self.tune_logs),
            "holdout_logs": list(self.holdout_logs),
            "holdout_original": self.holdout_original,
            "holdout_tuned": self.holdout_tuned,
            "output": str(self.output),
            "wall_s": self.wall_s,
        }


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


def score_log(
    text: str,
    *,
    suffix: str,
    node: str | None,
    log: str,
    reference: str | None,
    reference_topic: str = DEFAULT_REFERENCE_TOPIC,
) -> LogScore:
    """Score one log under the configuration ``text`` (the Dask task of a trial): its ATE RMSE
    with a ``reference``, else its NIS consistency; a failed run scores inf with its error."""
    # a trial's gate warnings, repeated over every trial, would drown the output: the worker
    # keeps only errors while it runs the trial
    logger = logging.getLogger("roboloc")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with tempfile.TemporaryDirectory(prefix="roboloc-tune-") as folder:
            path = Path(folder) / f"trial{suffix}"
            path.write_text(text, encoding="utf-8")
            config = load_filter_config(path, node=node)
        ref = None if reference is None else read_trajectory(reference, topic=reference_topic)
        scored = run_and_score(config, log, reference=ref)
        if ref is not None and scored.ate_rmse_m is not None:
            return LogScore(log=log, score=scored.ate_rmse_m, ate_rmse_m=scored.ate_rmse_m)
        consistency = consistency_term(scored.nis_per_dof)
        prediction = prediction_term(scored.prediction_error)
        return LogScore(
            log=log,
            score=consistency + prediction,
            consistency=consistency,
            prediction=prediction,
        )
    except (RobolocError, OSError) as err:
        return LogScore(log=log, score=math.inf, error=f"{type(err).__name__}: {err}")
    finally:
        logger.setLevel(level)


def _mean(scores: Sequence[LogScore]) -> float:
    return sum(s.score for s in scores) / len(scores) if scores else math.inf


class _Scorer:
    """Submits configurations over logs to the client and waits for their mean scores."""

    def __init__(
        self,
        client: Any,
        *,
        suffix: str,
        node: str | None,
        references: Mapping[str, str | None],
        reference_topic: str,
    ) -> None:
        self.client = client
        self.suffix = suffix
        self.node = node
        self.references = references
        self.reference_topic = reference_topic

    def submit(self, text: str, logs: Sequence[str]) -> list[Any]:
        return [
            self.client.submit(
                score_log,
                text,
                suffix=self.suffix,
                node=self.node,
                log=log,
                reference=self.references.get(log),
                reference_topic=self.reference_topic,
                pure=False,
            )
            for log in logs
        ]

    def mean(self, text: str, logs: Sequence[str]) -> float:
        return _mean(self.client.gather(self.submit(text, logs)))


def _holdout(logs: Sequence[str], holdout: int) -> tuple[list[str], list[str]]:
    if holdout < 0 or holdout >= len(logs):
        raise ConfigError(
            f"The 'holdout' parameter must be at least 0 and below the number of logs "
            f"({len(logs)}). Got {holdout}."
        )
    cut = len(logs) - holdout
    return list(logs[:cut]), list(logs[cut:])


def _references(logs: Sequence[str], references: Sequence[str] | None) -> dict[str, str | None]:
    if not references:
        return dict.fromkeys(logs)
    if len(references) != len(logs):
        raise ConfigError(
            f"The 'references' parameter must give one reference per log ({len(logs)}). "
            f"Got {len(references)}."
        )
    return {log: str(ref) for log, ref in zip(logs, references, strict=True)}


def tune(
    config_path: str | os.PathLike[str],
    logs: Sequence[str | os.PathLike[str]],
    *,
    params: str | Sequence[str],
    trials: int,
    output: str | os.PathLike[str],
    references: Sequence[str | os.PathLike[str]] | None = None,
    reference_topic: str = DEFAULT_REFERENCE_TOPIC,
    holdout: int = 0,
    seed: int = 0,
    workers: int | None = None,
    scheduler: str | None = None,
    node: str | None = None,
    progress: bool = True,
) -> TuneResult:
    """Search ``params`` (a SPEC, :func:`~roboloc.fleet._spec.parse_spec`) over the logs with
    ``trials`` optuna trials; write the best configuration to ``output`` and a report next to
    it (``<output stem>.report.json`` and ``.png``).  The last ``holdout`` logs are not
    searched over: the original and tuned configurations are scored on them.

    Raises:
        ConfigError: the configuration, SPEC or options are invalid, the file is not YAML,
            or the ``fleet`` extra is not installed.
        DataError: every trial failed.
    """
    optuna = import_optuna()
    started = time.perf_counter()
    if trials < 1:
        raise ConfigError(f"The 'trials' parameter must be at least 1. Got {trials}.")
    if not is_yaml_file(config_path):
        raise ConfigError(
            f"The configuration of roboloc tune must be a YAML parameter file (ROS 2 "
            f"'ros__parameters' or ROS 1 rosparam YAML, .yaml / .yml), the formats it writes the "
            f"tuned values back into; a launch XML file is read by roboloc run but not edited. "
            f"Got {config_path}. Move the filter's parameters into a YAML file (<rosparam "
            f'command="load" file=...> in the launch file) and tune that.'
        )
    names = [str(p) for p in logs]
    if not names:
        raise ConfigError("The 'logs' parameter must name at least one log. Got none.")
    refs = _references(names, [str(r) for r in references] if references else None)
    tune_logs, held = _holdout(names, holdout)
    source = str(config_path)
    try:
        text = Path(config_path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"Cannot read the parameter file {config_path}: {err}") from err
    config: FilterConfig = load_filter_config(config_path, node=node)
    space = parse_spec(params, config)
    edit_yaml_text(text, {p.name: p.low for p in space}, config, source=source)  # fails early
    kind = (
        "mean ATE RMSE (m)"
        if all(refs.values())
        else "mean |ln(NIS/dof)| per sensor + mean ln(RMS innovation) per variable"
    )
    out = Path(output)
    if not out.resolve().parent.is_dir():
        raise DataError(f"The output folder {out.resolve().parent} does not exist.")

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=seed, constant_liar=True)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    # the original values are the first trial; one outside its range (a threshold left
    # unset) is taken at the range's nearest end, the closest the search comes to it
    study.enqueue_trial({p.name: min(max(p.start, p.low), p.high) for p in space})
    enqueued = all(p.low <= p.start <= p.high for p in space)
    suffix = Path(config_path).suffix
    objectives: list[float | None] = []
    with fleet_client(workers=workers, scheduler=scheduler) as client:
        scorer = _Scorer(
            client, suffix=suffix, node=node, references=refs, reference_topic=reference_topic
        )
        parallel = max(1, sum(client.nthreads().values()))
        bar = ProgressBar(trials, label="trials", enabled=progress)
        try:
            while len(objectives) < trials:
                asked = [study.ask() for _ in range(min(parallel, trials - len(objectives)))]
                pending = []
                for trial in asked:
                    values = {
                        p.name: trial.suggest_float(p.name, p.low, p.high, log=True) for p in space
                    }
                    trial_text = edit_yaml_text(text, values, config, source=source)
                    pending.append((trial, scorer.submit(trial_text, tune_logs)))
                for trial, futures in pending:
                    value = _mean(client.gather(futures))
                    if math.isfinite(value):
                        study.tell(trial, value)
                        objectives.append(value)
                    else:
                        study.tell(trial, state=optuna.trial.TrialState.FAIL)
                        objectives.append(None)
                    bar.advance(failed=not math.isfinite(value))
        finally:
            bar.close()
        done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
        if not done:
            raise DataError(f"Every one of the {trials} trials failed on the logs.")
        best = study.best_trial
        best_values = {p.name: float(best.params[p.name]) for p in space}
        tuned_text = edit_yaml_text(text, best_values, config, source=source)
        held_original = scorer.mean(text, held) if held else None
        held_tuned = scorer.mean(tuned_text, held) if held else None
        # an original value outside its range (a threshold left unset, inf) cannot be a
        # trial: the original file is then scored on the searched logs on its own
        start_value = objectives[0] if enqueued else scorer.mean(text, tune_logs)
    out.write_text(tuned_text, encoding="utf-8")
    result = TuneResult(
        parameters=space,
        best_values=best_values,
        best_objective=float(best.value),
        start_objective=start_value
        if start_value is not None and math.isfinite(start_value)
        else None,
        objectives=tuple(objectives),
        importances=_importances(optuna, study, len(done)),
        tune_logs=tuple(tune_logs),
        holdout_logs=tuple(held),
        holdout_original=held_original,
        holdout_tuned=held_tuned,
        objective_kind=kind,
        output=out,
        report=out.with_suffix(".report.json"),
        wall_s=time.perf_counter() - started,
    )
    _write_report(result)
    return result


def _importances(optuna: Any, study: Any, completed: int) -> dict[str, float]:
    """optuna's fANOVA importances; empty when too few trials finished to compute them."""
    if completed < 2:
        return {}
    try:
        found = optuna.importance.get_param_importances(study)
    except (ValueError, RuntimeError):
        return {}
    return {str(k): float(v) for k, v in found.items()}


def _write_report(result: TuneResult) -> None:
    """``<output>.report.json`` and the objective over trials as ``<output>.report.png``."""
    document = result.to_dict()
    result.report.write_text(
        json.dumps(document, indent=2, allow_nan=False) + "\n", encoding="utf-8"
    )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, ax = plt.subplots(figsize=(6.0, 3.6))
    points = [(k + 1, v) for k, v in enumerate(result.objectives) if v is not None]
    if points:
        xs, ys = zip(*points, strict=True)
        best = [min(ys[: k + 1]) for k in range(len(ys))]
        ax.plot(xs, ys, "o", ms=3, color="tab:blue", label="trial")
        ax.step(xs, best, where="post", color="tab:red", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel(result.objective_kind)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(result.report.with_suffix(".png"), dpi=90)
    plt.close(figure)
