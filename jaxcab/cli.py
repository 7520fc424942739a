"""Command line of jaxcab.

    jaxcab demo [--quick | --full] [--out DIR] [--resume]     three mocks fitted, table, figures
    jaxcab lens-demo [--out DIR]                              the lens overview figure
    jaxcab simulate --case baseline --configuration cross --p-min 700 --seed 0 [--quick] -o mock.npz
    jaxcab fit mock.npz --method epl_shear|epl_shear_multipoles|cab [--n-realizations N]
               [--sample [--sigma nuts|laplace]] -o DIR
    jaxcab report DIR [DIR ...]                               table + figures of fitted folders

Arguments and paths are checked before jax and the fit stack are imported, so a typo is
reported at once. demo, fit and simulate keep compiled programs on disk
(``$JAXCAB_CACHE_DIR``, default ~/.cache/jaxcab/xla; ``JAXCAB_NO_COMPILE_CACHE=1``: off).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import warnings
from pathlib import Path

from jaxcab._runtime import enable_compilation_cache
from jaxcab.vocabulary import (
    MACRO_INITS,
    MACRO_METHODS,
    METHODS,
    JaxcabDeprecationWarning,
    method_name,
)

# The choices the parser offers, written here so that parsing imports nothing heavy;
# tests/test_cli.py checks that they are the library's (mocks.make.CASES,
# mocks.configuration.CONFIGURATIONS).
CASES = ("baseline", "multipoles", "multipoles_physical", "subhalo")
CONFIGURATIONS = ("cross", "cusp", "fold")


def _method(text: str) -> str:
    """--method: an old spelling mapped with a warning; argparse then checks the choices."""
    return method_name(text, (*METHODS, text), what="--method", stacklevel=2)


def _cab_init(text: str) -> str:
    """--cab-init: an old macromodel name mapped with a warning; paths and 'truth' as given."""
    return method_name(text, (*MACRO_METHODS, text), what="--cab-init", stacklevel=2)

_MACRO_INIT_HELP = ("how the macromodel starts: 'truth' (the mock's true lens; the default "
                    "until the data-only global search lands) or 'generic' (from the data)")


def _add_demo(sub) -> None:
    p = sub.add_parser("demo", help="the flux-ratio demo: three mocks, EPL + shear and CAB fits, "
                                    "table and figures")
    p.add_argument("--out", default="jaxcab_demo", help="output folder (default: jaxcab_demo)")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_const", dest="size", const="quick",
                      help="a few minutes: 16 px cutouts, 10 realisations, Laplace sigmas "
                           "(no NUTS)")
    size.add_argument("--full", action="store_const", dest="size", const="full",
                      help="the paper's sizes (200 x 200 px, 40 px cutouts, real hosts): slow")
    size.add_argument("--tiny", action="store_const", dest="size", const="tiny",
                      help=argparse.SUPPRESS)  # tests only: not meaningful numbers
    p.add_argument("--resume", action="store_true",
                   help="reuse the mocks and fits already in --out")
    p.add_argument("--macro-init", choices=MACRO_INITS, default=None,
                   help=_MACRO_INIT_HELP + " (default: jaxcab.demo.MACRO_INIT)")
    p.set_defaults(size="standard")


def _add_simulate(sub) -> None:
    p = sub.add_parser("simulate", help="simulate one mock quad and save it (.npz)")
    p.add_argument("--case", default="baseline", choices=CASES)
    p.add_argument("--configuration", default=None, choices=CONFIGURATIONS,
                   help="cross, cusp or fold (default: any)")
    p.add_argument("--p-min", type=float, default=700.0, help="lensing information P_min")
    p.add_argument("--seed", type=int, default=0)
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_const", dest="size", const="standard",
                      help="the demo's small mock (theta_E 1.5\", 90 px, 18 px cutouts, "
                           "Sersic host) instead of the paper's full size")
    size.add_argument("--tiny", action="store_const", dest="size", const="tiny",
                      help=argparse.SUPPRESS)
    p.add_argument("-o", "--output", required=True, help="mock file to write (.npz)")
    p.set_defaults(size="full")


def _add_fit(sub) -> None:
    p = sub.add_parser("fit", help="fit a mock file; writes DIR/mock.npz and fit_<method>.npz")
    p.add_argument("mock", help="a mock file of 'jaxcab simulate'")
    p.add_argument("--method", required=True, type=_method, choices=METHODS)
    p.add_argument("--n-realizations", type=int, default=30,
                   help="CAB noise realisations (default 30)")
    p.add_argument("--sample", action="store_true",
                   help="NUTS after the fit: sigma (macromodel), Sigma_stat (CAB)")
    p.add_argument("--sigma", choices=("nuts", "laplace"), default="nuts",
                   help="with --sample: NUTS (default, the paper's) or the Fisher matrix at the "
                        "best fit (laplace: seconds)")
    p.add_argument("--num-warmup", type=int, default=300)
    p.add_argument("--num-samples", type=int, default=500)
    p.add_argument("--n-starts", type=int, default=8, help="optimiser starts (default 8)")
    p.add_argument("--max-steps", type=int, default=500, help="BFGS steps (default 500)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--macro-init", choices=MACRO_INITS, default="truth",
                   help=_MACRO_INIT_HELP)
    p.add_argument("--n-max", type=int, default=5,
                   help="the source's shapelet order (default 5, the paper's)")
    p.add_argument("--exclude", choices=("none", "far_side"), default="none",
                   help="CAB: leave out the cutout pixels beyond a critical curve of the "
                        "starting lens (far_side; not in the paper; default none)")
    p.add_argument("--cab-init", default="epl_shear", type=_cab_init,
                   help="CAB start: a macromodel, 'epl_shear' (the default) or "
                        "'epl_shear_multipoles' (DIR/fit_<that>.npz if there, else a new fit "
                        "of it), 'truth', or a fit file of 'jaxcab fit' (fit_epl_shear*.npz)")
    p.add_argument("-o", "--output", required=True, help="result folder")


def _add_report(sub) -> None:
    p = sub.add_parser("report", help="table and figures of result folders of 'jaxcab fit'")
    p.add_argument("folders", nargs="+")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--table", default=None, help="also write the table to this file")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxcab", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_demo(sub)
    lens = sub.add_parser("lens-demo", help="lens overview: caustics, images, CAB quantities")
    lens.add_argument("--out", default="jaxcab_demo")
    _add_simulate(sub)
    _add_fit(sub)
    _add_report(sub)
    try:  # the campaign subcommand lives with the campaign runner, when installed
        from jaxcab.campaign.cli import add_calibrate_parser, add_campaign_parser
    except ImportError:
        pass
    else:
        add_campaign_parser(sub)
        add_calibrate_parser(sub)
    return parser


def _simulate(args) -> int:
    from jaxcab.demo import SIZES
    from jaxcab.mocks import make_mock

    mock = make_mock(args.case, args.configuration, args.p_min, seed=args.seed,
                     **SIZES[args.size]["mock"])
    path = mock.save(args.output)
    print(f"wrote {path}: {args.case}, {mock.truth.configuration}, SNR_arc = "
          f"{mock.snr_arc:.0f}, P_min = {mock.p_min:.0f}, {mock.frame.nx} x {mock.frame.ny} px, "
          f"cutouts {[c.ny for c in mock.cutouts]} px")
    return 0


def _cab_start(args, folder: Path):
    from jaxcab.fit.results import FitResult
    from jaxcab.report import find_fit_file, load_fit

    if args.cab_init == "truth":
        return "truth"
    if args.cab_init in MACRO_METHODS:
        path = find_fit_file(folder, args.cab_init)
        if path is None:
            return args.cab_init  # run_fit fits that macromodel first
    else:
        path = Path(args.cab_init)
    result, _, info = load_fit(path)
    if not isinstance(result, FitResult):
        raise ValueError(f"--cab-init {path} does not hold a macromodel fit")
    print(f"CAB init from {path}")
    args.macro_init = info.get("macro_init", "generic")  # how that macromodel started
    return result


def _fit(args) -> int:
    from jaxcab.mocks import Mock
    from jaxcab.report import run_fit, save_fit

    mock = Mock.load(args.mock)
    folder = Path(args.output)
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / "mock.npz"
    if not target.exists():
        shutil.copyfile(args.mock, target)
    elif not target.samefile(args.mock) and target.read_bytes() != Path(args.mock).read_bytes():
        raise ValueError(f"{folder} already holds the fits of another mock (mock.npz differs "
                         f"from {args.mock}): use another -o folder")
    nuts = dict(num_warmup=args.num_warmup, num_samples=args.num_samples,
                chunk_size=min(100, args.num_samples))
    cab_init = _cab_start(args, folder) if args.method == "cab" else None
    if args.macro_init == "truth":
        print("NOTE: the macromodel starts (or started) at the TRUE lens (--macro-init truth)")
    kw = dict(seed=args.seed, macro_init=args.macro_init, n_realizations=args.n_realizations,
              sample=args.sample, nuts=nuts, n_starts=args.n_starts, max_steps=args.max_steps,
              cab_init=cab_init, macro_sigma=args.sigma, cab_sigma=args.sigma,
              n_max=args.n_max, cab_exclude=None if args.exclude == "none" else args.exclude)
    print(f"fitting {args.mock} by {args.method} ...")
    result, view, info = run_fit(mock, args.method, **kw)
    info["mock_file"] = str(args.mock)
    path = save_fit(folder, args.method, result, view, info)
    print(f"wrote {path}")
    return 0


def check_args(args) -> None:
    """``ValueError`` for numbers out of range and input paths that are not there: checked
    before anything heavy is imported."""
    if args.command == "fit":
        if args.n_realizations < 1:
            raise ValueError(f"--n-realizations must be >= 1, got {args.n_realizations}")
        for name in ("n_starts", "max_steps", "num_samples"):
            if getattr(args, name) < 1:
                flag = "--" + name.replace("_", "-")
                raise ValueError(f"{flag} must be >= 1, got {getattr(args, name)}")
        if not Path(args.mock).is_file():
            raise ValueError(f"no mock file at {args.mock}")
        if args.method == "cab" and args.cab_init not in (*MACRO_METHODS, "truth") \
                and not Path(args.cab_init).is_file():
            raise ValueError(f"--cab-init: no fit file at {args.cab_init} (or one of "
                             f"{(*MACRO_METHODS, 'truth')})")
    elif args.command == "report":
        for folder in map(Path, args.folders):
            if not (folder / "mock.npz").is_file():
                raise ValueError(f"{folder} is not a result folder (no mock.npz)")


def main(argv: list[str] | None = None) -> int:
    with warnings.catch_warnings():
        # old spellings (flags, files) are the user's to fix: one line each on stderr
        # (Python would hide them, or name the argparse line that read the flag)
        warnings.simplefilter("default", JaxcabDeprecationWarning)
        show = warnings.showwarning

        def say(message, category, filename, lineno, file=None, line=None):
            if issubclass(category, JaxcabDeprecationWarning):
                print(f"jaxcab: warning: {message}", file=sys.stderr)
            else:
                show(message, category, filename, lineno, file, line)

        warnings.showwarning = say
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_args(args)
        if args.command in ("demo", "fit", "simulate"):
            enable_compilation_cache()
        if args.command == "demo":
            from jaxcab.demo import run_demo

            run_demo(args.out, size=args.size, resume=args.resume, macro_init=args.macro_init)
        elif args.command == "lens-demo":
            from jaxcab.demo import run_lens_demo

            run_lens_demo(args.out)
        elif args.command == "simulate":
            return _simulate(args)
        elif args.command == "fit":
            return _fit(args)
        elif args.command == "report":
            from jaxcab.report import write_report

            write_report(args.folders, figures=not args.no_figures, table_path=args.table)
        elif hasattr(args, "func"):  # subcommands registered by add-ons (campaign)
            return int(args.func(args) or 0)
    except ValueError as err:
        print(f"jaxcab {args.command}: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
