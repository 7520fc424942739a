"""Real quads end to end: an HST F814W image in, CAB flux ratios out, against JWST MIRI.

For each lens folder of the shared ``real_quads`` data set (``jaxcab.io.real_quads``):

1. the observation: the HST frame as it is (RA to the left, lenstronomy's pixel-to-sky map),
   the pixel PSF with samana's PSF variance map, 2" cutouts;
2. the macromodel from the data: EPL + shear + multipoles m = 1, 3, 4 (``--model``), the
   published model's lens light (one Sérsic, plus ``--lens-light N`` extra concentric ones),
   PSJ1606's satellite SIS with its light tied to it, the published run's priors (slope,
   axis ratio, multipoles, satellite), a 5 mas image-position term, with ``--sky`` a flat
   sky level (one linear amplitude), with ``--core`` a soft core of a quarter sample spacing
   in the source's and lens light's Sérsics (the satellite's SIS and light always have one:
   ``jaxcab.fit.setups.CORE_SAMPLES``); certified at its end (whitened gradient and Hessian
   eigenvalues, ``jaxcab.fit.certify``); started from the
   published model's *start* values (``--init published``: its initial guess, not its
   result), from the image positions alone (``--init generic``: the global search) or from
   an earlier fit of the same data (``--init PATH`` to its ``macro.npz``); its
   Laplace sigma (half-width of the central 50%);
3. the CAB started from that macromodel (it inherits the lens light): ``--cab N`` residual
   resamplings (the paper's 30), Sigma_stat from the Laplace covariance, Sigma_sys from
   jaxcab's default calibration (``jaxcab.stats.DEFAULT_SIGMA_S``: baseline mocks at 50 mas
   pixels and an 80 mas PSF, *not* calibrated for these HST data: say so beside the result);
4. per lens ``<out>/<lens>/``: ``summary.json`` (every number below, and the CAB's departure
   from the macromodel, which the resampled data sets are built on: the CAB's own error on
   this lens), ``cutouts.png`` (data,
   model, normalised residuals per cutout, macromodel and CAB), the fits (``macro.npz``,
   ``cab.npz``); for all lenses ``table.md`` and ``ratios.png`` (predicted vs measured).

Nothing reads a truth: these are real data. Resumable: a lens whose ``summary.json``
exists with ``--cab`` realisations is not refitted, and a finished macromodel
(``macro.npz``) or CAB of that size (``cab.npz``) is loaded rather than refitted
(``--force`` refits both), so an interrupted run keeps what it finished.

Usage: ``python examples/real_quads.py [LENS ...] [--root DIR] [--out DIR] [--cab 30]
[--init published|generic|PATH] [--model epl_shear_multipoles] [--lens-light 0] [--max-steps 500]
[--starts 3] [--polish] [--sky] [--core] [--force]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import jaxcab
from jaxcab._runtime import enable_compilation_cache
from jaxcab.io.real_quads import SHARED_LENSES, find_real_quads, load_real_quad
from jaxcab.stats import PAIR_LABELS

#: image-position uncertainty of the published fits (arcsec)
SIGMA_ASTRO = 0.005
#: |delta F| levels of the flags (sigma)
LEVELS = (3.0, 5.0)


def default_root() -> Path:
    root = find_real_quads(__file__)
    if root is None:
        raise SystemExit("real_quads folder not found: pass --root or set JAXCAB_REAL_QUADS")
    return root


def cutout_maps(obs, result, params=None) -> dict:
    """Data, model and normalised residuals ``(4, H, W)`` of a fit on the observation's own
    cutouts, its imaging chi² and the number of pixels."""
    import jax.numpy as jnp

    from jaxcab.likelihood import log_likelihood

    inp = jaxcab.fit.fit_inputs(obs)
    params = result.params if params is None else params
    p = {k: jnp.asarray(v) for k, v in params.items()}
    lens, light, ps = result.model.build(p)
    res = log_likelihood(inp.problem, inp.data, lens, light, ps)
    mask = np.asarray(inp.problem.mask).reshape(np.shape(res.model))
    # the sky is the last unlensed amplitude (before the point sources), per arcsec²
    sky = (float(res.amplitudes[light.n_linear - 1]) * obs.frame.pixel_area
           if result.model.sky else None)
    return {"data": np.where(mask, np.asarray(inp.data.data).reshape(mask.shape), np.nan),
            "model": np.where(mask, np.asarray(res.model), np.nan),
            "residual": np.where(mask, np.asarray(res.residuals), np.nan),
            "chi2": float(res.chi2), "n_pixels": int(res.n_pixels), "sky_per_pixel": sky}


def fit_lens(q, args, folder: Path) -> tuple[dict, object, object]:
    """The macromodel and CAB fits of one :class:`~jaxcab.io.real_quads.RealQuad`, each saved
    in ``folder`` when done (a finished macromodel is loaded, not refitted, unless
    ``--force``)."""
    from jaxcab.fit.storage import load_result, save_result

    saved = folder / "macro.npz"
    if saved.exists() and not args.force:
        macro, _, info = load_result(saved)
        print(f"  macromodel: loaded from {saved}", flush=True)
        times = {"macro_s": float(info.get("wall_s", float("nan")))}
    else:
        macro, times = _fit_macro(q, args)
        save_result(saved, macro, info={"lens": q.name, "wall_s": times["macro_s"]})
    times["cab_s"] = 0.0
    cab = None
    saved = folder / "cab.npz"
    if args.cab and saved.exists() and not args.force:
        cab, _, info = load_result(saved)
        if np.size(cab.converged) == args.cab:
            print(f"  CAB: loaded from {saved}", flush=True)
            times["cab_s"] = float(info.get("wall_s", float("nan")))
            return times, macro, cab
        cab = None
    if args.cab:
        t1 = time.time()
        cab = jaxcab.fit_cab(q.observation, n_realizations=args.cab, init=macro,
                             max_steps=args.max_steps, sample="laplace", certify=True,
                             resample=args.resample)
        times["cab_s"] = time.time() - t1
        print(f"  CAB: {times['cab_s']:.0f} s, {int(np.sum(cab.converged))}/{args.cab} "
              "converged", flush=True)
        save_result(saved, cab, info={"lens": q.name, "wall_s": times["cab_s"]})
    return times, macro, cab


def _fit_macro(q, args):
    multipoles = args.model == "epl_shear_multipoles"
    comps = q.lens_light_components()
    base = comps[0]
    for k in range(args.lens_light):  # extra concentric Sérsics, generic shapes
        comps.append({**base, "R_sersic": base["R_sersic"] * (0.3, 3.0, 0.1)[k % 3],
                      "n_sersic": 1.0 + 2.0 * (k % 2)})
    if args.init == "published":
        init = q.start_params(multipoles=multipoles)
    elif args.init == "generic":
        init = "generic"
    else:  # an earlier fit of these data: its parameters (not a truth)
        from jaxcab.fit.storage import load_result

        init = {k: np.asarray(v) for k, v in load_result(args.init)[0].params.items()}
    t0 = time.time()
    macro = jaxcab.fit_macromodel(
        q.observation, args.model, init=init, lens_light=comps, satellite=q.satellite(),
        priors=q.priors(multipoles=multipoles), sigma_astro=SIGMA_ASTRO,
        n_starts=args.starts, max_steps=args.max_steps, polish=args.polish, sample="laplace",
        sky=args.sky, certify=True, sersic_core="auto" if args.core else 0.0)
    t_macro = time.time() - t0
    print(f"  macromodel: {t_macro:.0f} s, loss {macro.loss:.1f}, converged {macro.converged}, "
          f"|grad| {macro.grad_norm:.2g}, Hessian eigenvalues [{macro.hess_min:.2g}, "
          f"{macro.hess_max:.2g}], certified {macro.certified}", flush=True)
    return macro, {"macro_s": t_macro}


def _g(v) -> str:
    return "-" if v is None else f"{v:.2g}"


def _sigma(result) -> list | None:
    return None if result is None or result.sigma is None else np.asarray(result.sigma).tolist()


def shown_realization(cab) -> int:
    """The CAB realisation shown and scored on the data: the first converged one (else 0)."""
    ok = np.flatnonzero(np.asarray(cab.converged))
    return int(ok[0]) if ok.size else 0


def fit_maps(obs, macro, cab) -> list[tuple[str, dict]]:
    """``(label, cutout_maps)`` of the macromodel and, if any, the CAB's shown realisation."""
    maps = [("macro", cutout_maps(obs, macro))]
    if cab is not None:
        r0 = shown_realization(cab)
        maps.append((f"CAB (realisation {r0})",
                     cutout_maps(obs, cab, {k: v[r0] for k, v in cab.params.items()})))
    return maps


def summarise(q, macro, cab, maps: list[tuple[str, dict]], times: dict, args) -> dict:
    f_obs, c_obs = q.log_flux_ratios()
    s_obs = np.sqrt(np.diag(c_obs))
    mm = maps[0][1]
    s = q.start
    out = {
        "lens": q.name, "init": args.init, "model": args.model,
        "n_lens_light": int(macro.model.n_lens_light), "wall_s": times,
        "F_miri": f_obs.tolist(), "sigma_miri": s_obs.tolist(),
        "macro": {
            "F": np.asarray(macro.log_flux_ratios).tolist(), "sigma": _sigma(macro),
            "loss": macro.loss, "converged": macro.converged, "grad_norm": macro.grad_norm,
            "certified": macro.certified, "hess_min": macro.hess_min,
            "hess_max": macro.hess_max, "sky": bool(macro.model.sky),
            "sersic_core": macro.model.sersic_core,
            "satellite_core": macro.model.satellite_core if macro.model.satellite else None,
            "sky_per_pixel": mm["sky_per_pixel"],
            "chi2_red": mm["chi2"] / mm["n_pixels"], "n_pixels": mm["n_pixels"],
            "theta_E": float(macro.params["theta_E"]), "gamma": float(macro.params["t"]) + 1.0,
            **{k: float(v) for k, v in macro.derived.items()},
            "laplace_error": (macro.search or {}).get("laplace_error"),
        },
        "published_start": {"theta_E": s["theta_E"], "gamma": s["gamma"],
                            "gamma_ext": float(np.hypot(s["gamma1"], s["gamma2"]))},
    }
    if cab is not None:
        ok = np.asarray(cab.converged)
        cm = maps[1][1]
        out["cab"] = {
            "F": np.asarray(cab.log_flux_ratios).tolist(), "sigma": _sigma(cab),
            "n_realizations": int(ok.size), "n_converged": int(ok.sum()),
            "n_certified": None if cab.certified is None else int(np.sum(cab.certified)),
            "sigma_s": cab.sigma_s, "c": cab.c, "stat_kind": cab.stat_kind,
            "chi2_red_on_data": cm["chi2"] / cm["n_pixels"],
            "realization_shown": shown_realization(cab),
            "median_loss": float(np.median(cab.losses[np.arange(ok.size), cab.best])),
            # the resampled data sets are the macromodel's image plus resampled noise, so
            # this is the CAB's error on a lens whose truth is that macromodel
            "minus_macro": (np.asarray(cab.log_flux_ratios)
                            - np.asarray(macro.log_flux_ratios)).tolist(),
            "spread": np.std(np.asarray(cab.per_realization)[ok], axis=0).tolist(),
        }
    for name in ("macro", "cab"):
        if name not in out or out[name]["sigma"] is None:
            continue
        f = np.asarray(out[name]["F"])
        tot = np.sqrt(np.asarray(out[name]["sigma"]) ** 2 + s_obs**2)
        d = (f - f_obs) / tot
        out[name]["deltaF"] = d.tolist()
        out[name]["flags"] = {f"{k:g}sigma": [PAIR_LABELS[i] for i in np.flatnonzero(
            np.abs(d) > k)] for k in LEVELS}
    return out


def plot_cutouts(path: Path, name: str, maps: list[tuple[str, dict]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    for label, m in maps:
        if not rows:
            rows.append(("data", m["data"], "viridis"))
        rows += [(f"{label} model", m["model"], "viridis"),
                 (f"{label} (d - m) / sigma, chi2_red {m['chi2'] / m['n_pixels']:.2f}",
                  m["residual"], "RdBu_r")]
    fig, axes = plt.subplots(len(rows), 4, figsize=(11, 2.7 * len(rows)), squeeze=False)
    for r, (title, img, cmap) in enumerate(rows):
        for k in range(4):
            ax = axes[r, k]
            a = img[k]
            kw = dict(vmin=-4, vmax=4) if cmap == "RdBu_r" else dict(
                vmin=np.nanpercentile(rows[0][1][k], 1), vmax=np.nanpercentile(rows[0][1][k], 99.5))
            ax.imshow(a, origin="lower", cmap=cmap, **kw)
            ax.set_xticks([])
            ax.set_yticks([])
            if k == 0:
                ax.set_ylabel(title, fontsize=8)
            if r == 0:
                ax.set_title(f"image {k} (pixel axes)", fontsize=9)
    fig.suptitle(name)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_ratios(path: Path, summaries: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(summaries), figsize=(4.2 * len(summaries), 3.6),
                             squeeze=False)
    x = np.arange(6)
    for ax, s in zip(axes[0], summaries, strict=True):
        ax.errorbar(x, s["F_miri"], s["sigma_miri"], fmt="ko", label="JWST MIRI", capsize=2)
        for dx, name, fmt in ((0.15, "macro", "s"), (0.3, "cab", "D")):
            if name in s:
                sig = s[name]["sigma"] or [0.0] * 6
                ax.errorbar(x + dx, s[name]["F"], sig, fmt=fmt, capsize=2,
                            label=f"{'EPL+shear+multipoles' if name == 'macro' else 'CAB'}")
        ax.set_xticks(x, PAIR_LABELS)
        ax.set_title(s["lens"])
        ax.set_ylabel("F_ij = ln(f_i / f_j)")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def table(summaries: list[dict]) -> str:
    lines = ["| lens | pair | MIRI | macro | dF | CAB | dF |", "|---|---|---|---|---|---|---|"]
    for s in summaries:
        for k, name in enumerate(PAIR_LABELS):
            row = [s["lens"], name, f"{s['F_miri'][k]:.3f} ± {s['sigma_miri'][k]:.3f}"]
            for fit in ("macro", "cab"):
                if fit in s and s[fit]["sigma"] is not None:
                    row += [f"{s[fit]['F'][k]:.3f} ± {s[fit]['sigma'][k]:.3f}",
                            f"{s[fit]['deltaF'][k]:+.1f}"]
                elif fit in s:
                    row += [f"{s[fit]['F'][k]:.3f}", "-"]
                else:
                    row += ["-", "-"]
            lines.append("| " + " | ".join(row) + " |")
    lines += ["", "CAB - macro (the CAB's error on the macromodel's own image: the data sets are "
              "its model plus resampled noise) and the spread (std) of the converged "
              "realisations:", "", "| lens | " + " | ".join(PAIR_LABELS) + " |",
              "|---|" + "---|" * 6]
    for s in summaries:
        c = s.get("cab")
        if c and "minus_macro" in c:
            lines.append(f"| {s['lens']} | " + " | ".join(
                f"{d:+.2f} ({sd:.2f})" for d, sd in zip(c["minus_macro"], c["spread"],
                                                       strict=True)) + " |")
    lines += ["", "| lens | wall macro / CAB (s) | macro chi2_red | converged, grad, "
              "certified (Hessian min) | theta_E "
              "(start) | gamma (start) | gamma_ext (start) | CAB converged (certified) | "
              "CAB chi2_red on the data |", "|---|---|---|---|---|---|---|---|---|"]
    for s in summaries:
        m, p = s["macro"], s["published_start"]
        c = s.get("cab", {})
        lines.append(
            f"| {s['lens']} | {s['wall_s']['macro_s']:.0f} / {s['wall_s']['cab_s']:.0f} | "
            f"{m['chi2_red']:.2f} | {m['converged']}, {m['grad_norm']:.2g}, "
            f"{m.get('certified')} ({_g(m.get('hess_min'))}) | "
            f"{m['theta_E']:.3f} ({p['theta_E']:.3f}) | {m['gamma']:.2f} ({p['gamma']:.2f}) | "
            f"{m['gamma_ext']:.3f} ({p['gamma_ext']:.3f}) | "
            + (f"{c['n_converged']}/{c['n_realizations']} ({c['n_certified']}) | "
               f"{c['chi2_red_on_data']:.2f} |" if c else "- | - |"))
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("lenses", nargs="*", default=list(SHARED_LENSES))
    ap.add_argument("--root", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=Path("examples/results/real_quads"))
    ap.add_argument("--cab", type=int, default=30, help="CAB residual resamplings (0: none)")
    ap.add_argument("--resample", default="cab", choices=("cab", "macro"),
                    help="whose residuals the CAB realisations resample: the CAB's own fit of "
                         "the image (default) or the macromodel's (every committed run before "
                         "2026-12-25)")
    ap.add_argument("--init", default="published",
                    help="published, generic, or the path of an earlier fit's macro.npz")
    ap.add_argument("--model", choices=("epl_shear", "epl_shear_multipoles"),
                    default="epl_shear_multipoles")
    ap.add_argument("--lens-light", type=int, default=0,
                    help="extra concentric lens-light Sérsics beyond the published one")
    ap.add_argument("--max-steps", type=int, default=500)
    ap.add_argument("--starts", type=int, default=3, help="macromodel starts")
    ap.add_argument("--polish", action="store_true",
                    help="restart the macromodel at its best start (fit_macromodel's polish)")
    ap.add_argument("--sky", action="store_true",
                    help="fit a flat sky level (one more linear amplitude)")
    ap.add_argument("--core", action="store_true",
                    help="a soft core of a quarter sample spacing in the source's and lens "
                         "light's Sersics (the satellite always has one)")
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args()
    root = args.root or default_root()
    unknown = [name for name in args.lenses if not (root / name).is_dir()]
    if unknown:
        raise SystemExit(f"no lens folder {unknown} under {root}")
    if args.init not in ("published", "generic") and not Path(args.init).is_file():
        raise SystemExit(f"--init must be published, generic or an existing macro.npz, got "
                         f"{args.init!r}")
    enable_compilation_cache()
    for lens in args.lenses:
        folder = args.out / lens
        done = folder / "summary.json"
        if done.exists() and not args.force and (
                not args.cab or json.loads(done.read_text()).get("cab", {}).get(
                    "n_realizations") == args.cab):
            print(f"== {lens}: done (summary.json exists; --force refits)", flush=True)
            continue
        folder.mkdir(parents=True, exist_ok=True)
        print(f"== {lens}", flush=True)
        q = load_real_quad(root / lens)
        times, macro, cab = fit_lens(q, args, folder)
        maps = fit_maps(q.observation, macro, cab)
        summary = summarise(q, macro, cab, maps, times, args)
        plot_cutouts(folder / "cutouts.png", q.name, maps)
        (folder / "summary.json").write_text(json.dumps(summary, indent=1))
        print(table([summary]), flush=True)
    summaries = [json.loads((args.out / lens / "summary.json").read_text())
                 for lens in SHARED_LENSES if (args.out / lens / "summary.json").exists()]
    if summaries:
        (args.out / "table.md").write_text(table(summaries))
        plot_ratios(args.out / "ratios.png", summaries)


if __name__ == "__main__":
    main()
