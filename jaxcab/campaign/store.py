"""The results store of a campaign: one folder, one JSON file per finished task.

Layout of ``DIR``::

    DIR/spec.toml            the spec the campaign was started with (copied once)
    DIR/tasks.json           the task list (ids and their mock / fit options)
    DIR/results/<id>.json    one finished task (plain numbers, see jaxcab.campaign.worker)
    DIR/failures/<id>.json   one failed task: error, traceback, attempts

Every file is written atomically (a temporary file in the same folder, then ``os.replace``):
a campaign killed at any point leaves only whole files, and a rerun skips every id that has a
result. A success removes the task's failure record; a failure never overwrites a result.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from jaxcab.campaign.spec import CampaignSpec, Task, parse_spec

FORMAT = "jaxcab-campaign"
VERSION = 1


def _default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _clean(obj):
    """NaN / inf -> None recursively (strict JSON)."""
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    return obj


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` via a temporary file and ``os.replace``."""
    text = json.dumps(_clean(json.loads(json.dumps(obj, default=_default))), indent=1,
                      allow_nan=False)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class Store:
    """A campaign folder (see the module docstring). ``Store.create(dir, spec)`` starts or
    reopens one (the spec must give the same task list as the stored one, or only add
    tasks); ``Store(dir)`` opens an existing one."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not (self.root / "tasks.json").is_file():
            raise ValueError(f"{self.root} is not a campaign folder (no tasks.json)")
        meta = json.loads((self.root / "tasks.json").read_text())
        if meta.get("format") != FORMAT or meta.get("version") != VERSION:
            raise ValueError(f"{self.root}/tasks.json: not a {FORMAT} v{VERSION} file")
        self.name: str = meta["name"]
        self.tasks: list[Task] = [Task.from_dict(d) for d in meta["tasks"]]

    # -- creation ---------------------------------------------------------------------------
    @classmethod
    def create(cls, root: str | Path, spec: CampaignSpec) -> Store:
        root = Path(root)
        (root / "results").mkdir(parents=True, exist_ok=True)
        (root / "failures").mkdir(exist_ok=True)
        tasks = [t.to_dict() for t in spec.tasks]
        index = root / "tasks.json"
        if index.is_file():
            old = cls(root)
            if old.name != spec.name:
                raise ValueError(f"{root} holds campaign {old.name!r}, not {spec.name!r}")
            new_ids = {t.id for t in spec.tasks}
            kept = [t.to_dict() for t in old.tasks if t.id not in new_ids]
            tasks = kept + tasks  # tasks of an earlier spec version stay listed
        else:
            (root / "spec.toml").write_text(spec.source)
        write_json_atomic(index, {"format": FORMAT, "version": VERSION, "name": spec.name,
                                  "tasks": tasks})
        return cls(root)

    # -- reading ----------------------------------------------------------------------------
    def _ids(self, sub: str) -> set[str]:
        return {p.stem for p in (self.root / sub).glob("*.json")}

    def done_ids(self) -> set[str]:
        return self._ids("results")

    def failed_ids(self) -> set[str]:
        """Ids with a failure record and no result."""
        return self._ids("failures") - self.done_ids()

    def pending(self, ids: set[str] | None = None) -> list[Task]:
        """Tasks (of ``ids``, default all) without a result, in task order."""
        done = self.done_ids()
        return [t for t in self.tasks if t.id not in done and (ids is None or t.id in ids)]

    def result(self, task_id: str) -> dict:
        return json.loads((self.root / "results" / f"{task_id}.json").read_text())

    def failure(self, task_id: str) -> dict:
        return json.loads((self.root / "failures" / f"{task_id}.json").read_text())

    def results(self, ids: set[str] | None = None) -> list[dict]:
        """Every stored result (of ``ids``), in task order."""
        done = self.done_ids()
        return [self.result(t.id) for t in self.tasks
                if t.id in done and (ids is None or t.id in ids)]

    def spec(self) -> CampaignSpec | None:
        p = self.root / "spec.toml"
        return parse_spec(p.read_text()) if p.is_file() else None

    # -- writing ----------------------------------------------------------------------------
    def write_result(self, task_id: str, result: dict) -> None:
        write_json_atomic(self.root / "results" / f"{task_id}.json", result)
        fail = self.root / "failures" / f"{task_id}.json"
        if fail.exists():
            fail.unlink()

    def write_failure(self, task_id: str, error: str, traceback: str, attempts: int = 1) -> None:
        if (self.root / "results" / f"{task_id}.json").exists():
            return
        write_json_atomic(self.root / "failures" / f"{task_id}.json",
                          {"id": task_id, "error": error, "traceback": traceback,
                           "attempts": attempts})

    def status(self, ids: set[str] | None = None) -> dict[str, int]:
        """Counts of ``total``, ``done``, ``failed``, ``pending`` (over ``ids``, default all)."""
        all_ids = {t.id for t in self.tasks} if ids is None else set(ids)
        done = self.done_ids() & all_ids
        failed = self.failed_ids() & all_ids
        return {"total": len(all_ids), "done": len(done), "failed": len(failed),
                "pending": len(all_ids) - len(done) - len(failed)}
