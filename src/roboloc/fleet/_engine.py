"""The distributed engine: a Dask client on a local cluster or on a scheduler's address.

Dask (``distributed``), optuna and tqdm are the optional extra ``fleet``; they are imported
here, inside functions, so that ``import roboloc.fleet`` costs nothing without them.
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from collections.abc import Iterator
from typing import Any

from roboloc.errors import ConfigError

__all__ = ["MISSING_FLEET", "ProgressBar", "as_completed", "fleet_client", "import_optuna"]

MISSING_FLEET = (
    "roboloc batch and roboloc tune need the optional extra 'fleet' (Dask's distributed, "
    "optuna, tqdm): pip install 'roboloc[fleet]' ({err})."
)


def _distributed() -> Any:
    try:
        import distributed
    except ImportError as err:
        raise ConfigError(MISSING_FLEET.format(err=err)) from err
    return distributed


def import_optuna() -> Any:
    """optuna, or a ConfigError naming the extra to install."""
    try:
        import optuna
    except ImportError as err:
        raise ConfigError(MISSING_FLEET.format(err=err)) from err
    return optuna


@contextlib.contextmanager
def fleet_client(*, workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A ``distributed.Client``: connected to ``scheduler`` (``tcp://host:port``), or to a
    local cluster of ``workers`` processes (default 2) with one thread each, closed on exit.

    Raises:
        ConfigError: both or a bad ``workers`` given, the scheduler cannot be reached, or the
            extra is not installed.
    """
    if workers is not None and scheduler is not None:
        raise ConfigError(
            f"The 'workers' and 'scheduler' parameters exclude each other. Got workers={workers} "
            f"and scheduler={scheduler!r}."
        )
    if workers is not None and workers < 1:
        raise ConfigError(f"The 'workers' parameter must be at least 1. Got {workers}.")
    distributed = _distributed()
    # the engine's own INFO lines (scheduler, nanny, worker start and stop) are not the user's
    if not logging.getLogger().isEnabledFor(logging.DEBUG):
        logging.getLogger("distributed").setLevel(logging.ERROR)
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as err:
            raise ConfigError(f"Cannot connect to the Dask scheduler {scheduler}: {err}") from err
        try:
            yield client
        finally:
            client.close()
        return
    with warnings.catch_warnings():
        # the scheduler's HTTP server (health checks) moves off a busy port 8787 and says so
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        cluster = distributed.LocalCluster(
            n_workers=2 if workers is None else workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
    client = distributed.Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def as_completed(futures: list[Any]) -> Any:
    """``distributed.as_completed`` over ``futures``."""
    return _distributed().as_completed(futures)


class ProgressBar:
    """A tqdm bar of tasks done, failed and left (on stderr; silent when ``enabled`` is False)."""

    def __init__(self, total: int, *, label: str, enabled: bool = True) -> None:
        self.done = 0
        self.failed = 0
        self.total = total
        self._bar: Any = None
        if enabled:
            try:
                from tqdm import tqdm
            except ImportError as err:
                raise ConfigError(MISSING_FLEET.format(err=err)) from err
            self._bar = tqdm(total=total, desc=label, unit="task", leave=True)
            self._show()

    def _show(self) -> None:
        if self._bar is not None:
            left = self.total - self.done - self.failed
            self._bar.set_postfix(done=self.done, failed=self.failed, left=left, refresh=True)

    def advance(self, *, failed: bool) -> None:
        if failed:
            self.failed += 1
        else:
            self.done += 1
        if self._bar is not None:
            self._bar.update(1)
            self._show()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
