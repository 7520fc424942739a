"""The one-file npz storage helper, kept here for callers that import it from ``jaxcab.io``;
it lives in :mod:`jaxcab._npz` (the bottom layer, so that mocks and fits can use it)."""

from jaxcab._npz import read_npz_json

__all__ = ["read_npz_json"]
