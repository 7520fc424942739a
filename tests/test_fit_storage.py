"""Fit files describe data, never code: jaxcab.fit.storage rebuilds only the classes of its
closed registry; a crafted type name is refused and nothing runs."""

import json

import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab._atomic import _umask
from jaxcab.fit import FitResult, MacroModel
from jaxcab.fit.storage import TYPES, load_result, save_result


def _result():
    one = np.array([1.0])
    return FitResult(MacroModel(), {"theta_E": np.array(1.5)}, {"q": 0.8}, np.ones(4),
                     np.zeros(6), 1.0, True, one, np.array([True]), np.array([3]), 2.0, 0.1,
                     0.2)


def _crafted(tmp_path, edit):
    path = save_result(tmp_path / "ok.npz", _result())
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays.pop("metadata")))
    edit(meta["layout"])
    out = tmp_path / "evil.npz"
    np.savez(out, metadata=np.array(json.dumps(meta)), **arrays)
    return out


def test_round_trip_of_a_registered_result(tmp_path):
    back, extra, info = load_result(save_result(tmp_path / "r.npz", _result(), info={"a": 1}))
    assert isinstance(back, FitResult) and back.model == MacroModel()
    np.testing.assert_array_equal(back.params["theta_E"], 1.5)
    assert extra == {} and info == {"a": 1}
    assert set(TYPES) >= {"FitResult", "CABResult", "MacroModel", "CABModel", "Posterior"}


@pytest.mark.parametrize("name", [
    "jaxcab.cli:os.system", "jaxcab.io.fits:np.save", "subprocess:Popen", "builtins:eval",
    "jaxcab.fit.results:np.save", "os.system", "FitResult.__init__", "", 3,
])
@pytest.mark.parametrize("where", ["top", "nested"])
def test_crafted_type_names_are_refused_and_run_nothing(tmp_path, name, where):
    marker = tmp_path / "ran"

    def edit(layout):
        target = layout if where == "top" else layout["fields"]["model"]
        target["type"] = name
        target["fields"] = {"command": {"kind": "value", "value": f"touch {marker}"},
                            "file": {"kind": "value", "value": str(marker)},
                            "arr": {"kind": "value", "value": 1}}

    with pytest.raises(ValueError, match="refusing to rebuild"):
        load_result(_crafted(tmp_path, edit))
    assert not marker.exists()


def test_unknown_fields_and_foreign_top_level_types_are_refused(tmp_path):
    def extra_field(layout):
        layout["fields"]["__class__"] = {"kind": "value", "value": 1}

    with pytest.raises(ValueError, match="not fields of FitResult"):
        load_result(_crafted(tmp_path, extra_field))

    def model_on_top(layout):
        layout.update(layout["fields"]["model"])

    with pytest.raises(ValueError, match="not a FitResult or CABResult"):
        load_result(_crafted(tmp_path, model_on_top))


def test_only_registered_types_are_stored(tmp_path):
    class Foreign:
        pass

    r = _result()
    bad = FitResult(**{**r.__dict__, "search": {"info": Foreign()}})
    with pytest.raises(ValueError, match="cannot store"):
        save_result(tmp_path / "x.npz", bad)


def test_fit_files_are_written_atomically_with_normal_modes(tmp_path, monkeypatch):
    import os

    path = save_result(tmp_path / "fit.npz", _result())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.npz"]  # no temporary left
    assert os.stat(path).st_mode & 0o777 == 0o666 & ~_umask()
    # a writer that fails midway leaves the old file untouched and no temporary
    good = path.read_bytes()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(RuntimeError):
        save_result(path, _result())
    assert path.read_bytes() == good
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.npz"]


def test_figures_are_saved_atomically(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxcab._atomic import save_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    save_figure(fig, tmp_path / "f.png", dpi=50)
    plt.close(fig)
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]
