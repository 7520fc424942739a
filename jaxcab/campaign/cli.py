"""``jaxcab campaign run | status | report | robustness`` and ``jaxcab calibrate``: the
campaign sub-commands.

Wire them into a parser with :func:`add_campaign_parser` (and :func:`add_calibrate_parser`);
the handler is ``args.func``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxcab.vocabulary import CAB_DEFLECTORS, CAB_IMAGES, SOLVERS


def add_campaign_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``campaign {run,status,report}`` to an ``argparse`` sub-parser set; the handler is
    stored as ``func`` on the parsed namespace (call ``args.func(args)``)."""
    p = subparsers.add_parser("campaign", help="run, inspect and report mock campaigns (Dask)")
    sub = p.add_subparsers(dest="campaign_command", required=True)
    run = sub.add_parser("run", help="run (or resume) the tasks of a TOML spec")
    run.add_argument("spec", help="campaign spec (TOML)")
    run.add_argument("--out", default=None,
                     help="campaign folder (default: campaigns/<spec name>)")
    run.add_argument("--workers", type=int, default=None,
                     help="worker processes of the LocalCluster (default: cores / threads)")
    run.add_argument("--threads-per-worker", type=int, default=1,
                     help="threads per worker (XLA intra-op threads too; default 1)")
    run.add_argument("--scheduler", default=None,
                     help="address of a running Dask scheduler to use instead of a "
                          "LocalCluster (e.g. tcp://host:8786)")
    run.add_argument("--no-retry-failed", action="store_true",
                     help="leave tasks with a failure record alone")
    run.add_argument("--report", action="store_true", help="write the report at the end")
    run.set_defaults(func=cmd_run)
    st = sub.add_parser("status", help="counts of done / failed / pending tasks")
    st.add_argument("dir", help="campaign folder")
    st.add_argument("--failures", action="store_true", help="list the failed tasks' errors")
    st.set_defaults(func=cmd_status)
    rep = sub.add_parser("report", help="histograms, false-positive and systematics tables")
    rep.add_argument("dir", help="campaign folder")
    rep.add_argument("--out", default=None, help="report folder (default: DIR/report)")
    rep.set_defaults(func=cmd_report)
    rob = sub.add_parser("robustness", help="the CAB robustness check: a base campaign and "
                         "its variants (the same mocks refitted), combined mock by mock")
    rob.add_argument("base", help="campaign folder of the base analysis")
    rob.add_argument("variants", nargs="+", help="campaign folders of the variants")
    rob.add_argument("--out", default=None, help="report folder (default: BASE/robustness)")
    rob.set_defaults(func=cmd_robustness)
    return p


def add_calibrate_parser(subparsers) -> argparse.ArgumentParser:
    """Add ``calibrate`` (:func:`jaxcab.campaign.calibrate.calibrate_systematics`)."""
    p = subparsers.add_parser("calibrate", help="calibrate the CAB's systematic error "
                              "(sigma_s, c) on high-SNR mocks of a set-up (resumable)")
    p.add_argument("--case", default="baseline",
                   choices=("baseline", "multipoles_physical", "subhalo"))
    p.add_argument("--n-mocks", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cutout-size", type=int, default=40, help="pixels")
    p.add_argument("--pixel-scale", type=float, default=0.05, help="arcsec")
    p.add_argument("--psf-sigma", type=float, default=0.08, help="arcsec")
    p.add_argument("--cab", default="sie", choices=CAB_DEFLECTORS)
    p.add_argument("--p-min", type=float, default=5e5)
    p.add_argument("--supersampling", type=int, default=1)
    p.add_argument("--images", default="noisy", choices=CAB_IMAGES)
    p.add_argument("--solver", default="bfgs", choices=SOLVERS)
    p.add_argument("--max-steps", type=int, default=1000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--scheduler", default=None, help="a running Dask scheduler's address")
    p.add_argument("--out", default=None, help="campaign folder (default calibrations/<row>)")
    p.add_argument("--plot", default=None, help="write S against |mu| to this file")
    p.set_defaults(func=cmd_calibrate)
    return p


def cmd_calibrate(args) -> int:
    for flag, v in (("--n-mocks", args.n_mocks), ("--workers", args.workers),
                    ("--cutout-size", args.cutout_size), ("--max-steps", args.max_steps)):
        if v < 1:
            raise ValueError(f"{flag} must be >= 1, got {v}")
    from jaxcab.campaign.calibrate import calibrate_systematics

    client = None
    if args.scheduler:
        from dask.distributed import Client

        client = Client(args.scheduler)
    try:
        cal = calibrate_systematics(
            args.case, args.n_mocks, args.seed, cutout_size=args.cutout_size,
            pixel_scale=args.pixel_scale, psf_sigma=args.psf_sigma, cab=args.cab,
            p_min=args.p_min, supersampling=args.supersampling, images=args.images,
            solver=args.solver, max_steps=args.max_steps, out=args.out, client=client,
            n_workers=args.workers)
    except KeyboardInterrupt:
        print("interrupted: finished mocks are kept; rerun the same command to resume")
        return 130
    finally:
        if client is not None:
            client.close()
    if args.plot:
        cal.plot_vs_magnification(args.plot)
    s = cal.summary()
    print(f"sigma_s = {s['sigma_s']:.4g} +- {s['sigma_s_err']:.2g}, c = {s['c']:.4g}, "
          f"PCC = {s['pcc']:.3g} (12-pair convention {s['pcc_12']:.3g}), robust sigma "
          f"{s['sigma_mad']:.3g}; {s['n_used']} of {s['n_mocks']} mocks used "
          f"({s['n_certified']} certified); paper {s['paper_sigma_s']}")
    if s["not_used"]:
        print("left out: " + ", ".join(s["not_used"]))
    return 0


def _require(path: str, kind: str) -> Path:
    """``path`` as a Path; ``ValueError`` if it is not an existing ``kind`` ("file" or
    "folder"), raised before the campaign modules (dask, the fits) are imported."""
    p = Path(path)
    if not (p.is_file() if kind == "file" else p.is_dir()):
        raise ValueError(f"no campaign {'spec file' if kind == 'file' else 'folder'} at {p}")
    return p


def cmd_run(args) -> int:
    _require(args.spec, "file")
    for flag, value in (("--workers", args.workers), ("--threads-per-worker",
                                                     args.threads_per_worker)):
        if value is not None and value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    from jaxcab.campaign.runner import CampaignStalled, default_threads, run_campaign
    from jaxcab.campaign.spec import load_spec
    from jaxcab.campaign.store import StoreLocked

    spec = load_spec(args.spec)
    out = Path(args.out) if args.out else Path("campaigns") / spec.name
    tpw = args.threads_per_worker
    workers = args.workers or max(1, default_threads() // tpw)
    client = None
    if args.scheduler:
        from dask.distributed import Client

        client = Client(args.scheduler)
    try:
        summary = run_campaign(spec, out, client=client, n_workers=workers,
                               threads_per_worker=tpw, retry_failed=not args.no_retry_failed)
    except KeyboardInterrupt:
        print(f"interrupted: finished tasks are in {out}; rerun the same command to resume")
        return 130
    except (CampaignStalled, StoreLocked) as err:
        print(f"jaxcab campaign run: {err}; finished tasks are in {out}", file=sys.stderr)
        return 3
    finally:
        if client is not None:
            client.close()
    if args.report:
        from jaxcab.campaign.report import write_report

        print(f"report: {write_report(out)}")
    return 0 if summary.failed == 0 else 1


def cmd_status(args) -> int:
    _require(args.dir, "folder")
    from jaxcab.campaign.store import Store

    store = Store(args.dir)
    s = store.status()
    print(f"{store.name}: {s['done']}/{s['total']} done, {s['failed']} failed, "
          f"{s['pending']} pending")
    groups = dict.fromkeys(t.group for t in store.tasks)
    for g in groups:
        gs = store.status({t.id for t in store.tasks if t.group == g})
        print(f"  {g}: {gs['done']}/{gs['total']} done, {gs['failed']} failed")
    if args.failures:
        for tid in sorted(store.failed_ids()):
            print(f"  FAILED {tid}: {store.failure(tid)['error'][:300]}")
    return 0


def cmd_robustness(args) -> int:
    for folder in (args.base, *args.variants):
        _require(folder, "folder")
    from jaxcab.campaign.robustness import write_robustness_report

    out = args.out or str(Path(args.base) / "robustness")
    path = write_robustness_report(args.base, args.variants, out)
    print(f"report written to {path}")
    return 0


def cmd_report(args) -> int:
    _require(args.dir, "folder")
    from jaxcab.campaign.report import write_report

    path = write_report(args.dir, args.out)
    print(f"report written to {path}")
    return 0
