"""Tests of the demo (jaxcab.demo): the flux-ratio demo end to end at the internal "tiny" size
on one case (plumbing, progress, files, resume), and the lens overview."""

import numpy as np
import pytest

from jaxcab.demo import SIZES, run_demo, run_lens_demo


@pytest.mark.slow  # compile-bound: two BFGS and two NUTS programs
def test_flux_ratio_demo_tiny_and_resume(tmp_path):
    lines = []
    cases = (("baseline", "cross", 1),)
    out = run_demo(tmp_path, size="tiny", cases=cases, log=lines.append)
    rows = out["rows"]
    assert len(rows) == 12 and {r.method for r in rows} == {"epl_shear", "cab"}
    macro = [r for r in rows if r.method == "epl_shear"]
    assert all(r.sigma is not None and np.isfinite(r.delta_f) for r in macro)
    # the tiny CAB fits may not converge: then the demo says so and keeps them without sigma
    cab = [r for r in rows if r.method == "cab"]
    assert all(r.sigma is not None for r in cab) or any("WARNING" in ln for ln in lines)
    # progress lines [k/N], the truth-init note, the table
    assert [ln.split("]")[0] for ln in lines if ln.startswith("[")] == [
        f"[{k}/4" for k in range(1, 5)]
    assert any("TRUE lens" in ln for ln in lines)
    assert any(ln.startswith("case") and "deltaF" in ln for ln in lines)
    folder = tmp_path / "baseline"
    for name in ("mock.npz", "fit_epl_shear.npz", "fit_cab.npz", "fit_epl_shear.png",
                 "fit_cab.png", "flux_ratio_corner.png", "flux_ratios.txt"):
        assert (folder / name).is_file(), name
    assert (tmp_path / "flux_ratios.txt").read_text().count("\n") == 14
    # resume: nothing refitted, the same table
    again = []
    out2 = run_demo(tmp_path, size="tiny", cases=cases, resume=True, log=again.append)
    assert sum("reused" in ln for ln in again) == 3
    assert [r.f_pred for r in out2["rows"]] == [r.f_pred for r in rows]


def test_demo_rejects_unknown_size(tmp_path):
    with pytest.raises(ValueError, match="size"):
        run_demo(tmp_path, size="huge")
    assert set(SIZES) == {"tiny", "quick", "standard", "full"}


@pytest.mark.slow
def test_lens_demo_still_runs(tmp_path):
    out = run_lens_demo(tmp_path, log=lambda s: None)
    assert out["figure"].is_file() and len(out["images"].x) == 4
