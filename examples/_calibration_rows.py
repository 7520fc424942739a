"""What the scripts that revisit a calibration row share (``sys_uncert_polish.py``,
``sys_uncert_profile.py``, ``sys_uncert_pairs.py``, ...): the row's records and tasks, a task's
mock and the images its fit was made on, the per-mock tables of ``sys_uncert.py`` read back,
and a CSV written a row at a time (an interrupted run keeps what it finished)."""

from __future__ import annotations

import contextlib
import csv
from collections.abc import Iterator
from pathlib import Path


def load_row(store_path):
    """``(results, calibration, tasks by id)`` of a calibration campaign folder."""
    from jaxcab.campaign.calibrate import calibration_from_results
    from jaxcab.campaign.store import Store

    store = Store(store_path)
    results = store.results()
    return results, calibration_from_results(results), {t.id: t for t in store.tasks}


def task_mock_and_images(task):
    """``(mock, images, fit options)`` of a task: its mock rebuilt and the frames its CAB fit
    used (:func:`jaxcab.campaign.worker.cab_images`), the options with their defaults."""
    from jaxcab.campaign.spec import FIT_DEFAULTS
    from jaxcab.campaign.worker import cab_images

    mock = task.mock.build()
    fit = {**FIT_DEFAULTS, **task.fit}
    return mock, cab_images(mock, fit, task.mock.seed), fit


def read_mocks(path) -> list[dict]:
    """The lines of a per-mock table of ``examples/sys_uncert.py``: ``seed`` (str, from the
    id), ``S`` (6,), ``used`` (bool) and ``hess_min`` (NaN in tables that predate it)."""
    import numpy as np

    from jaxcab.stats import PAIR_LABELS

    with open(path) as fh:
        return [{"seed": row["id"].split("-seed")[1].split("-")[0],
                 "S": np.array([float(row[f"S_{p}"]) for p in PAIR_LABELS]),
                 "used": row["used"] == "True",
                 "hess_min": float(row.get("hess_min") or "nan")}
                for row in csv.DictReader(fh)]


@contextlib.contextmanager
def csv_rows(path, keys) -> Iterator:
    """A ``write(row)`` that appends ``row`` (a dict over ``keys``) to the CSV ``path``,
    flushes it and prints it (floats rounded, without the id)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()

        def write(row: dict) -> None:
            w.writerow(row)
            fh.flush()
            print({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()
                   if k != "id"}, flush=True)

        yield write
