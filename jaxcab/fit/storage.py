"""Fit results on disk: a :class:`~jaxcab.fit.results.FitResult` or
:class:`~jaxcab.fit.results.CABResult` (with its NUTS :class:`~jaxcab.fit.sample.Posterior`
and search records, if any) in one ``.npz`` file: every array under its path
(``result.params.theta_E``, ``result.posterior.log_flux_ratios``, ...) and a JSON
``metadata`` entry with the scalars, the models' static configuration and the layout (the
nested dataclasses, NamedTuples, dicts and tuples, by field). Exact round trip (arrays with
their dtypes, Python scalars). Data files describe data, never code: the only classes rebuilt
are those of the closed registry :data:`TYPES` (by name, no import, no attribute walk);
any other type name is a ``ValueError``.

Callers may add their own arrays (``extra``, stored under ``extra.<name>``) and a JSON-able
``info`` dict (e.g. the mock file and the method), returned by :func:`load_result`.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from jaxcab._atomic import atomic_path
from jaxcab._npz import read_npz_json
from jaxcab.fit.global_search import PointSourceCandidates, SearchInfo
from jaxcab.fit.priors import GaussianPrior
from jaxcab.fit.results import CABResult, FitResult
from jaxcab.fit.sample import Posterior
from jaxcab.fit.setups import CABModel, MacroModel

FORMAT = "jaxcab-fit"
FORMAT_VERSION = 1

#: the closed registry of the classes a fit file may hold: stored name -> class
TYPES: dict[str, type] = {c.__name__: c for c in (
    FitResult, CABResult, MacroModel, CABModel, Posterior, SearchInfo, PointSourceCandidates,
    GaussianPrior)}
#: the names files written before the registry use (module:qualname of the time)
_LEGACY = {
    "jaxcab.fit.results:FitResult": "FitResult",
    "jaxcab.fit.results:CABResult": "CABResult",
    "jaxcab.fit.models:MacroModel": "MacroModel",
    "jaxcab.fit.models:CABModel": "CABModel",
    "jaxcab.fit.sample:Posterior": "Posterior",
    "jaxcab.fit.global_search:SearchInfo": "SearchInfo",
    "jaxcab.fit.global_search:PointSourceCandidates": "PointSourceCandidates",
}


def _is_array(v) -> bool:
    return hasattr(v, "shape") and hasattr(v, "dtype") and not isinstance(v, np.generic)


def _type_name(v) -> str:
    name = type(v).__name__
    if TYPES.get(name) is not type(v):
        raise ValueError(f"cannot store an object of type {type(v).__qualname__}: fit files "
                         f"hold only {sorted(TYPES)}")
    return name


def _load_type(name) -> type:
    """The registered class of a stored type name; ``ValueError`` for any other."""
    cls = TYPES.get(_LEGACY.get(name, name)) if isinstance(name, str) else None
    if cls is None:
        raise ValueError(f"refusing to rebuild type {name!r}: not a jaxcab class a fit file "
                         f"may hold ({', '.join(sorted(TYPES))})")
    return cls


def _encode(v, key: str, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """A JSON entry for ``v``; its arrays go to ``arrays`` under names from ``key``.
    Handles None, scalars, strings, arrays, dicts (str keys), lists, tuples, NamedTuples,
    dataclasses and equinox modules (fields in order, rebuilt by keyword)."""
    if v is None:
        return {"kind": "none"}
    if isinstance(v, bool | int | float | str | np.generic):
        return {"kind": "value", "value": v.item() if isinstance(v, np.generic) else v}
    if _is_array(v):
        arrays[key] = np.asarray(v)
        return {"kind": "array"}
    if isinstance(v, dict):
        if not all(isinstance(k, str) for k in v):
            raise ValueError(f"cannot store {key}: dict keys must be strings")
        return {"kind": "dict", "items": {k: _encode(x, f"{key}.{k}", arrays)
                                          for k, x in v.items()}}
    if isinstance(v, tuple) and hasattr(v, "_fields"):
        return {"kind": "object", "type": _type_name(v),
                "fields": {f: _encode(getattr(v, f), f"{key}.{f}", arrays) for f in v._fields}}
    if isinstance(v, tuple | list):
        return {"kind": type(v).__name__,
                "items": [_encode(x, f"{key}.{i}", arrays) for i, x in enumerate(v)]}
    if dataclasses.is_dataclass(v) and not isinstance(v, type):  # equinox modules too
        return {"kind": "object", "type": _type_name(v),
                "fields": {f.name: _encode(getattr(v, f.name), f"{key}.{f.name}", arrays)
                           for f in dataclasses.fields(v) if f.init}}
    raise ValueError(f"cannot store {key} of type {type(v).__name__}")


def _decode(entry: dict[str, Any], key: str, arrays: dict[str, np.ndarray]):
    kind = entry["kind"]
    if kind == "none":
        return None
    if kind == "value":
        return entry["value"]
    if kind == "array":
        return arrays[key]
    if kind == "dict":
        return {k: _decode(e, f"{key}.{k}", arrays) for k, e in entry["items"].items()}
    if kind in ("tuple", "list"):
        items = [_decode(e, f"{key}.{i}", arrays) for i, e in enumerate(entry["items"])]
        return tuple(items) if kind == "tuple" else items
    if kind == "object":
        cls = _load_type(entry["type"])
        fields = {f: _decode(e, f"{key}.{f}", arrays) for f, e in entry["fields"].items()}
        known = {f.name for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) \
            else set(cls._fields)
        if not set(fields) <= known:
            raise ValueError(f"{key}: fields {sorted(set(fields) - known)} are not fields of "
                             f"{cls.__name__}")
        return cls(**fields)
    raise KeyError(f"unknown entry kind {kind!r}")


def save_result(path: str | Path, result: FitResult | CABResult, *,
                extra: dict[str, np.ndarray] | None = None, info: dict | None = None) -> Path:
    """Write ``result`` (and ``extra`` arrays, the JSON-able ``info``) to one ``.npz``
    file; returns the path."""
    if not isinstance(result, FitResult | CABResult):
        raise ValueError(f"result must be a FitResult or CABResult, got {type(result).__name__}")
    arrays: dict[str, np.ndarray] = {}
    layout = _encode(result, "result", arrays)
    for name, x in (extra or {}).items():
        arrays[f"extra.{name}"] = np.asarray(x)
    meta = {"format": FORMAT, "version": FORMAT_VERSION, "layout": layout, "info": info or {}}
    try:
        arrays["metadata"] = np.array(json.dumps(meta))
    except TypeError as err:
        raise ValueError(f"info must be JSON-serialisable ({err})") from err
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, open(tmp, "xb") as fh:
        np.savez_compressed(fh, **arrays)
    return path


def load_result(path: str | Path) -> tuple[FitResult | CABResult, dict[str, np.ndarray], dict]:
    """Read a file of :func:`save_result`: ``(result, extra arrays, info)``. ``ValueError``
    for a missing, corrupt or foreign file."""
    arrays, meta = read_npz_json(path, "fit result", FORMAT, FORMAT_VERSION)
    try:
        result = _decode(meta["layout"], "result", arrays)
    except (KeyError, TypeError, AttributeError) as err:
        raise ValueError(f"{path} is missing fit content ({err})") from err
    if not isinstance(result, FitResult | CABResult):
        raise ValueError(f"{path} holds a {type(result).__name__}, not a FitResult or "
                         f"CABResult")
    extra = {k[len("extra."):]: v for k, v in arrays.items() if k.startswith("extra.")}
    return result, extra, meta["info"]
