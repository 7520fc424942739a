"""The fits give the numbers recorded before the fit layer was restructured
(``tests/data/same_numbers.json``, made by ``tests/data/make_same_numbers.py`` on the code of
that time): log flux ratios of ``fit_macromodel``, ``fit_cab`` (3 realisations),
``fisher_forecast`` and one campaign task, to 1e-10."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"
_spec = importlib.util.spec_from_file_location("make_same_numbers",
                                               DATA / "make_same_numbers.py")
make = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(make)
EXPECTED = json.loads((DATA / "same_numbers.json").read_text())


@pytest.fixture(scope="module")
def mock():
    return make.mock()


def _same(got, want, path=""):
    if isinstance(want, dict):
        assert set(got) == set(want), path
        for k in want:
            _same(got[k], want[k], f"{path}.{k}")
    elif want is None:
        assert got is None, path
    else:
        np.testing.assert_allclose(np.asarray(got, float), np.asarray(want, float),
                                   rtol=1e-10, atol=1e-10, err_msg=path)


@pytest.mark.parametrize("name", [
    "macro", "cab",
    pytest.param("fisher", marks=pytest.mark.slow),
    pytest.param("campaign", marks=pytest.mark.slow),
])
def test_same_numbers(mock, name):
    _same(make.compute(name, mock), EXPECTED[name], name)
