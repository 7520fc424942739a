"""Tests of the command line (jaxcab.cli): argument checks, and simulate -> fit (macro, then
CAB initialised from it) -> report on a tiny mock with a few optimiser steps (numbers not
meaningful: the plumbing is what is tested)."""

import dataclasses
import os
import shutil

import numpy as np
import pytest

from jaxcab.cli import build_parser, main
from jaxcab.fit import CABResult, FitResult
from jaxcab.fit.storage import load_result, save_result
from jaxcab.mocks import Mock
from jaxcab.report import load_fit
from jaxcab.vocabulary import JaxcabDeprecationWarning

# the CLI's on-disk XLA cache would outlive the test (and hide compile costs): off here
os.environ["JAXCAB_NO_COMPILE_CACHE"] = "1"


def test_parser_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["simulate", "--case", "baseline"])  # no -o
    with pytest.raises(SystemExit):
        build_parser().parse_args(["fit", "m.npz", "--method", "lbfgs", "-o", "d"])
    with pytest.raises(SystemExit):
        build_parser().parse_args(["demo", "--quick", "--full"])
    args = build_parser().parse_args(["demo"])
    assert args.size == "standard" and args.out == "jaxcab_demo"
    assert build_parser().parse_args(["demo", "--full"]).size == "full"
    fit = ["fit", "m.npz", "--method", "cab", "-o", "d", "--sample"]
    assert build_parser().parse_args(fit).sigma == "nuts"
    assert build_parser().parse_args([*fit, "--sigma", "laplace"]).sigma == "laplace"
    with pytest.raises(SystemExit):
        build_parser().parse_args([*fit, "--sigma", "mcmc"])
    a = build_parser().parse_args(fit)
    assert (a.n_max, a.exclude) == (5, "none")
    a = build_parser().parse_args([*fit, "--n-max", "8", "--exclude", "far_side"])
    assert (a.n_max, a.exclude) == (8, "far_side")
    with pytest.raises(SystemExit):
        build_parser().parse_args([*fit, "--exclude", "all"])
    from jaxcab.report import run_fit
    with pytest.raises(ValueError, match="cab_sigma must be"):
        run_fit(None, "cab", cab_sigma="mcmc")
    with pytest.raises(ValueError, match="cab_exclude must be"):
        run_fit(None, "cab", cab_exclude="all")
    with pytest.raises(TypeError, match="cab_init must be"):
        run_fit(None, "cab", cab_init=3)
    with pytest.raises(ValueError, match="cab_init must be one of"):
        run_fit(None, "cab", cab_init="sie")
    with pytest.raises(ValueError, match="macro_init must be"):
        run_fit(None, "cab", macro_init="random")
    with pytest.raises(ValueError, match="method must be"):
        run_fit(None, "sie")
    # old spellings: a warning naming the new one (stopped here by the bad cab_init)
    with pytest.warns(JaxcabDeprecationWarning) as seen, pytest.raises(TypeError):
        run_fit(None, "cab", macro_init=None, cab_init=3)
    assert "macro_init None is deprecated and read as 'generic'" in str(seen[0].message)
    with pytest.warns(JaxcabDeprecationWarning, match="cab_init 'macro'.*'epl_shear'"), \
            pytest.raises(TypeError, match="Mock"):  # no mock: it got as far as fitting
        run_fit(None, "cab", cab_init="macro", log=lambda s: None)


def test_errors_are_reported_not_raised(tmp_path, capsys):
    assert main(["fit", str(tmp_path / "none.npz"), "--method", "epl_shear", "-o",
                 str(tmp_path / "r")]) == 2
    assert "no mock file" in capsys.readouterr().err
    assert main(["report", str(tmp_path)]) == 2
    assert "not a result folder" in capsys.readouterr().err


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    mock_file = d / "m.npz"
    assert main(["simulate", "--case", "subhalo", "--configuration", "cross", "--p-min",
                 "2000", "--seed", "1", "--tiny", "-o", str(mock_file)]) == 0
    out = d / "result"
    fast = ["--n-starts", "1", "--max-steps", "5"]
    assert main(["fit", str(mock_file), "--method", "epl_shear", *fast, "-o", str(out)]) == 0
    assert main(["fit", str(mock_file), "--method", "cab", "--n-realizations", "2", *fast,
                 "--n-max", "4", "--exclude", "far_side", "-o", str(out)]) == 0
    return mock_file, out


@pytest.mark.slow
def test_simulate_fit_report(fitted, capsys):
    mock_file, out = fitted
    mock = Mock.load(mock_file)
    assert mock.case == "subhalo" and mock.truth.subhalo is not None
    assert Mock.load(out / "mock.npz").seed == mock.seed  # copied next to the fits
    macro, mview, minfo = load_fit(out / "fit_epl_shear.npz")
    cab, cview, cinfo = load_fit(out / "fit_cab.npz")
    assert isinstance(macro, FitResult) and isinstance(cab, CABResult)
    assert minfo["macro_init"] == "truth" and cinfo["cab_init"] == "epl_shear"
    assert (minfo["method"], cinfo["method"]) == ("epl_shear", "cab")
    assert cab.per_realization.shape == (2, 6) and macro.sigma is None
    assert cab.model.n_max == 4 and macro.model.n_max == 5 and cinfo["n_max"] == 4
    assert cinfo["cab_exclude"] == "far_side" and minfo["n_max"] == 5
    # the CAB start is the stored macromodel: its CAB quantities at the fitted images
    np.testing.assert_allclose(cab.init["ps_x"], macro.params["ps_x"])
    assert cview.method == "CAB" and mview.method == "EPL + shear"
    capsys.readouterr()
    assert main(["report", str(out), "--table", str(out / "t.txt")]) == 0
    printed = capsys.readouterr().out
    lines = (out / "t.txt").read_text().splitlines()
    assert len(lines) == 2 + 12  # header, rule, 6 pairs x 2 methods
    assert "F23" in printed and "CAB" in printed
    text = (out / "flux_ratios.txt").read_text()
    assert "init='truth'" in text and "no sigma" in text
    for name in ("fit_epl_shear.png", "fit_cab.png", "flux_ratio_corner.png"):
        assert (out / name).stat().st_size > 5_000
    # a folder of an older version (fit_macro.npz, method "macro") reports the same
    old = out.parent / "old"
    old.mkdir()
    shutil.copyfile(out / "mock.npz", old / "mock.npz")
    for new, name in (("fit_epl_shear.npz", "fit_macro.npz"), ("fit_cab.npz", "fit_cab.npz")):
        result, extra, info = load_result(out / new)
        info = {**info, **{k: "macro" for k in ("method", "cab_init")
                           if info.get(k) == "epl_shear"}}
        save_result(old / name, result, extra=extra, info=info)
    capsys.readouterr()
    assert main(["report", str(old), "--no-figures"]) == 0
    said = [m for m in capsys.readouterr().err.splitlines() if m.startswith("jaxcab: warning")]
    assert any("'fit_macro.npz'" in m and "'fit_epl_shear.npz'" in m for m in said), said
    assert sum("'macro'" in m for m in said) == 2, said  # the files' method and cab_init
    assert (old / "flux_ratios.txt").read_text() == text
    # a folder keeps the fits of one mock
    other = dataclasses.replace(mock, seed=99).save(out.parent / "other.npz")
    assert main(["fit", str(other), "--method", "epl_shear", "-o", str(out)]) == 2
    assert "another mock" in capsys.readouterr().err


def test_compilation_cache(monkeypatch, tmp_path):
    import jax

    from jaxcab._runtime import enable_compilation_cache

    monkeypatch.setenv("JAXCAB_NO_COMPILE_CACHE", "1")
    assert enable_compilation_cache() is None
    monkeypatch.delenv("JAXCAB_NO_COMPILE_CACHE")
    monkeypatch.setenv("JAXCAB_CACHE_DIR", str(tmp_path / "xla"))
    before = jax.config.jax_compilation_cache_dir
    try:
        assert enable_compilation_cache(min_compile_time_s=2.0) == tmp_path / "xla"
        assert (tmp_path / "xla").is_dir()
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "xla")
        assert jax.config.jax_persistent_cache_min_compile_time_secs == 2.0
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
    with pytest.raises(ValueError, match="min_compile_time_s"):
        enable_compilation_cache(tmp_path, min_compile_time_s=-1.0)
    with pytest.raises(TypeError, match="min_compile_time_s"):
        enable_compilation_cache(tmp_path, min_compile_time_s="1")


def test_choices_are_the_library_vocabulary():
    from jaxcab import cli, report, vocabulary
    from jaxcab.campaign import spec
    from jaxcab.fit import fisher, macro
    from jaxcab.mocks.configuration import CONFIGURATIONS
    from jaxcab.mocks.make import CASES

    assert cli.CASES == CASES and cli.CONFIGURATIONS == CONFIGURATIONS
    methods = ("epl_shear", "epl_shear_multipoles", "cab")
    assert cli.METHODS == report.METHODS == spec.METHODS == fisher.METHODS == methods
    assert macro.MODELS == spec.MODELS == vocabulary.MACRO_METHODS == methods[:2]
    assert macro.INITS == vocabulary.MACRO_INITS
    assert set(report.METHOD_LABELS) == set(report.METHOD_COLORS) == set(methods)


def test_old_method_names_are_read_with_a_warning(tmp_path, capsys):
    fit = ["fit", "m.npz", "-o", "d"]
    for old, new in (("macro", "epl_shear"), ("macro_multipoles", "epl_shear_multipoles")):
        with pytest.warns(JaxcabDeprecationWarning, match=f"--method '{old}'.*'{new}'"):
            assert build_parser().parse_args([*fit, "--method", old]).method == new
    with pytest.warns(JaxcabDeprecationWarning, match="--cab-init 'macro'.*'epl_shear'"):
        a = build_parser().parse_args([*fit, "--method", "cab", "--cab-init", "macro"])
    assert a.cab_init == "epl_shear"
    a = build_parser().parse_args([*fit, "--method", "cab", "--cab-init", "f.npz"])
    assert (a.cab_init, build_parser().parse_args([*fit, "--method", "cab"]).cab_init) == (
        "f.npz", "epl_shear")
    with pytest.raises(SystemExit):
        build_parser().parse_args([*fit, "--method", "macro_shear"])
    # the command line says so on stderr (Python hides library DeprecationWarnings)
    capsys.readouterr()
    assert main(["fit", str(tmp_path / "none.npz"), "--method", "macro", "-o",
                 str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0] == ("jaxcab: warning: --method 'macro' is deprecated and read as "
                      "'epl_shear': write 'epl_shear'"), err
    assert "no mock file" in err[1]


def test_paths_and_numbers_are_checked_first(tmp_path, capsys):
    mock = tmp_path / "m.npz"
    mock.write_bytes(b"")
    cases = [
        (["fit", str(mock), "--method", "epl_shear", "--n-realizations", "0", "-o", "r"],
         "--n-realizations must be >= 1"),
        (["fit", str(mock), "--method", "epl_shear", "--max-steps", "0", "-o", "r"],
         "--max-steps must be >= 1"),
        (["fit", str(mock), "--method", "cab", "--cab-init", str(tmp_path / "no.npz"), "-o",
          "r"], "--cab-init: no fit file"),
        (["report", str(tmp_path), str(tmp_path / "nonexistent_dir")], "not a result folder"),
        (["campaign", "run", str(tmp_path / "none.toml")], "no campaign spec file"),
        (["campaign", "run", str(mock), "--workers", "0"], "--workers must be >= 1"),
        (["campaign", "status", str(tmp_path / "none")], "no campaign folder"),
        (["campaign", "report", str(mock)], "no campaign folder"),
        (["campaign", "robustness", str(tmp_path), str(tmp_path / "v")], "no campaign folder"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        assert message in capsys.readouterr().err, argv
