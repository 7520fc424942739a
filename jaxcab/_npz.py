"""One-file storage: arrays plus a JSON ``metadata`` entry in a compressed ``.npz``, as
:meth:`jaxcab.mocks.Mock.save` and :func:`jaxcab.fit.storage.save_result` write them."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np


def read_npz_json(path: str | Path, what: str, fmt: str,
                  version: int) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """``(arrays, metadata)`` of a file written with ``metadata["format"] == fmt`` and
    ``metadata["version"] == version``; ``ValueError`` naming ``what`` (e.g. "mock") for a
    missing, corrupt, truncated or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no {what} file at {path}")
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
        meta = json.loads(str(arrays.pop("metadata")))
    except (zipfile.BadZipFile, OSError, EOFError, KeyError, json.JSONDecodeError,
            ValueError) as err:
        raise ValueError(f"{path} is not a readable jaxcab {what} file ({err})") from err
    if meta.get("format") != fmt or meta.get("version") != version:
        raise ValueError(f"{path}: format {meta.get('format')!r} v{meta.get('version')!r}, "
                         f"expected {fmt!r} v{version}")
    return arrays, meta
