"""The results store of a campaign: one folder, one JSON file per finished task.

Layout of ``DIR``::

    DIR/spec.toml            the spec the campaign was started with (copied once)
    DIR/tasks.json           the task list (ids and their mock / fit options)
    DIR/results/<id>.json    one finished task (plain numbers, see jaxcab.campaign.worker)
    DIR/failures/<id>.json   one failed task: error, traceback, attempts
    DIR/lock                 the pid of the run using the store (``flock``-ed while it runs)

Every file is written atomically (:mod:`jaxcab._atomic`: a temporary file in the same folder,
fsync, ``os.replace``, fsync of the folder): a campaign killed at any point leaves only whole
files, and a rerun skips every id that has a readable result. A result file that is not a
JSON object (truncated or corrupted by hand) does not count as done: it is listed by
:meth:`Store.bad_results` and rerun. A success removes the task's failure record; a failure
never overwrites a result. Task ids are checked (:func:`~jaxcab.campaign.spec.check_task_id`)
wherever they name a file, so a crafted ``tasks.json`` cannot write outside the store.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from jaxcab._atomic import write_text_atomic
from jaxcab.campaign.spec import CampaignSpec, Task, check_task_id, parse_spec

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
    """Write ``obj`` as strict JSON (NaN -> null) to ``path`` atomically (mode 0o644 less
    the umask)."""
    text = json.dumps(_clean(json.loads(json.dumps(obj, default=_default))), indent=1,
                      allow_nan=False)
    write_text_atomic(path, text)


def _read_json(path: Path) -> Any:
    """The JSON in ``path``; ``ValueError`` naming the file if it cannot be read or parsed."""
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: unreadable JSON ({type(err).__name__}: {err})") from err


class StoreLocked(RuntimeError):
    """Another live process holds the store's lock."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def lock_store(root: str | Path) -> Iterator[None]:
    """Hold ``root/lock`` for the duration (one run per store).

    An exclusive ``flock`` on the file, which the kernel releases when its holder dies, so a
    lock left by a killed run (a dead pid in the file) is taken over. Raises
    :class:`StoreLocked` naming the holder's pid if a live process holds it.
    """
    path = Path(root) / "lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            text = os.pread(fd, 64, 0).decode(errors="replace").strip()
            holder = f"pid {text}" if text.isdigit() and _pid_alive(int(text)) else \
                f"another process (lock file says {text!r})"
            raise StoreLocked(f"{root} is in use by {holder}: one run per campaign store "
                              f"(wait for it, or stop it; lock file {path})") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        os.fsync(fd)
        try:
            yield
        finally:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


class Store:
    """A campaign folder (see the module docstring). ``Store.create(dir, spec)`` starts or
    reopens one (the spec must give the same task list as the stored one, or only add
    tasks; under the runner's lock, and it removes the temporary files of writes that were
    killed before their rename); ``Store(dir)`` opens an existing one."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        if not (self.root / "tasks.json").is_file():
            raise ValueError(f"{self.root} is not a campaign folder (no tasks.json)")
        meta = _read_json(self.root / "tasks.json")
        if not isinstance(meta, dict) or meta.get("format") != FORMAT \
                or meta.get("version") != VERSION or not isinstance(meta.get("tasks"), list):
            raise ValueError(f"{self.root}/tasks.json: not a {FORMAT} v{VERSION} file")
        self.name: str = meta["name"]
        try:
            self.tasks: list[Task] = [Task.from_dict(d) for d in meta["tasks"]]
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"{self.root}/tasks.json: bad task entry: {err}") from err

    # -- creation ---------------------------------------------------------------------------
    @classmethod
    def create(cls, root: str | Path, spec: CampaignSpec) -> Store:
        root = Path(root)
        (root / "results").mkdir(parents=True, exist_ok=True)
        (root / "failures").mkdir(exist_ok=True)
        for sub in ("results", "failures"):  # the temporary files of writes killed mid-way
            for stale in (root / sub).glob(".*.tmp*"):
                stale.unlink(missing_ok=True)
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
            write_text_atomic(root / "spec.toml", spec.source)
        write_json_atomic(index, {"format": FORMAT, "version": VERSION, "name": spec.name,
                                  "tasks": tasks})
        return cls(root)

    # -- reading ----------------------------------------------------------------------------
    def _path(self, sub: str, task_id: str) -> Path:
        return self.root / sub / f"{check_task_id(task_id)}.json"

    def _files(self, sub: str) -> list[Path]:
        """The record files of ``sub``, sorted; not the hidden temporary files of a write
        that was killed before its rename (``jaxcab._atomic``: ``.NAME.XXXX.tmp.json``)."""
        return sorted(p for p in (self.root / sub).glob("*.json") if not p.name.startswith("."))

    def _ids(self, sub: str) -> set[str]:
        return {p.stem for p in self._files(sub)}

    def _readable(self) -> tuple[set[str], list[Path]]:
        good, bad = set(), []
        for p in self._files("results"):
            try:
                ok = isinstance(_read_json(p), dict)
            except ValueError:
                ok = False
            if ok:
                good.add(p.stem)
            else:
                bad.append(p)
        return good, bad

    def done_ids(self) -> set[str]:
        """Ids whose result file holds a JSON object (unreadable files are not done)."""
        return self._readable()[0]

    def bad_results(self) -> list[Path]:
        """Result files that are not a readable JSON object (truncated, corrupted)."""
        return self._readable()[1]

    def failed_ids(self) -> set[str]:
        """Ids with a failure record and no result."""
        return self._ids("failures") - self.done_ids()

    def pending(self, ids: set[str] | None = None) -> list[Task]:
        """Tasks (of ``ids``, default all) without a result, in task order."""
        done = self.done_ids()
        return [t for t in self.tasks if t.id not in done and (ids is None or t.id in ids)]

    def result(self, task_id: str) -> dict:
        """The stored result; ``ValueError`` naming the file if it is unreadable."""
        return _read_json(self._path("results", task_id))

    def failure(self, task_id: str) -> dict:
        return _read_json(self._path("failures", task_id))

    def results(self, ids: set[str] | None = None) -> list[dict]:
        """Every stored result (of ``ids``), in task order; ``ValueError`` naming any
        unreadable result file (a report must not silently leave one out)."""
        done, bad = self._readable()
        bad = [p for p in bad if ids is None or p.stem in ids]
        if bad:
            raise ValueError(f"{bad[0]}: unreadable JSON result" + (
                f" (and {len(bad) - 1} more: {', '.join(p.name for p in bad[1:4])})"
                if len(bad) > 1 else "") + "; rerun the campaign to redo it")
        return [self.result(t.id) for t in self.tasks
                if t.id in done and (ids is None or t.id in ids)]

    def spec(self) -> CampaignSpec | None:
        p = self.root / "spec.toml"
        return parse_spec(p.read_text()) if p.is_file() else None

    # -- writing ----------------------------------------------------------------------------
    def write_result(self, task_id: str, result: dict) -> None:
        write_json_atomic(self._path("results", task_id), result)
        fail = self._path("failures", task_id)
        if fail.exists():
            fail.unlink()

    def write_failure(self, task_id: str, error: str, traceback: str, attempts: int = 1) -> None:
        with contextlib.suppress(ValueError):
            if isinstance(self.result(task_id), dict):
                return  # a readable result is never shadowed
        write_json_atomic(self._path("failures", task_id),
                          {"id": task_id, "error": error, "traceback": traceback,
                           "attempts": attempts})

    def status(self, ids: set[str] | None = None) -> dict[str, int]:
        """Counts of ``total``, ``done``, ``failed``, ``pending`` (over ``ids``, default all)."""
        all_ids = {t.id for t in self.tasks} if ids is None else set(ids)
        done = self.done_ids() & all_ids
        failed = self.failed_ids() & all_ids
        return {"total": len(all_ids), "done": len(done), "failed": len(failed),
                "pending": len(all_ids) - len(done) - len(failed)}
