"""The CAB's own systematic error for a user's set-up (paper Appendix C, Table sys_uncert):
simulate high-SNR mocks of that set-up, fit each with the CAB from the true CAB quantities,
and estimate ``sigma_s`` and ``c`` from ``S = F_true - F_hat`` (:func:`jaxcab.stats.
systematic_covariance`). It runs as a campaign (:mod:`jaxcab.campaign.runner`): resumable
(finished mocks are kept), on local processes or any Dask cluster.

Conventions of the correlation: ``pcc = c² / sigma_s²`` with the paper's estimator of ``c²``
(the mean of the 24 ordered pairs of flux ratios sharing one label); errors consistent with
four magnifications give exactly 1/2 (:func:`~jaxcab.stats.systematic_covariance`).
``pcc_12 = pcc / 2`` is the same sum over the 12 unordered pairs divided by 24, the
normalisation that gives the paper's 0.21-0.25 for such errors. ``fit_cab(sigma_s=, c=)``
takes ``Calibration.sigma_s`` and ``Calibration.c`` (the budget of
:func:`~jaxcab.stats.systematic_covariance_matrix`).

Truth is used here by design (a calibration measures errors against the truth); the result
is a property of the set-up, not of a user's data.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import json
from pathlib import Path

import numpy as np

from jaxcab._atomic import save_figure, write_text_atomic
from jaxcab.campaign.runner import run_campaign
from jaxcab.campaign.spec import parse_spec
from jaxcab.campaign.store import Store
from jaxcab.fit.certify import Certificate
from jaxcab.stats import systematic_covariance

#: Table sys_uncert: (cutout ", PSF sigma mas, pixel mas, case, deflector) -> (sigma_s, PCC)
PAPER_SYS = {
    (2.0, 80, 50, "baseline", "sie"): (0.030, 0.24),
    (2.0, 80, 50, "multipoles_physical", "sie"): (0.031, 0.25),
    (2.0, 80, 50, "subhalo", "sie"): (0.034, 0.21),
    (2.5, 80, 50, "multipoles_physical", "sie"): (0.050, 0.22),
    (2.5, 120, 50, "multipoles_physical", "sie"): (0.045, 0.23),
    (2.5, 80, 25, "multipoles_physical", "sie"): (0.045, 0.21),
    (2.5, 80, 50, "multipoles_physical", "sis"): (0.061, 0.21),
}


@dataclasses.dataclass(frozen=True)
class Calibration:
    """Systematic errors of the CAB on ``n`` high-SNR mocks and the budget from them.

    ``errors`` (n, 6): S = F_true - F_hat (NaN where the fit failed); ``certified`` (n,):
    the fit ended at a certified optimum (:mod:`jaxcab.fit.certify`; all False when the
    fits were not certified); ``converged`` (n,); ``mu_true`` (n, 4) signed point-source
    magnifications and ``lambda_tan_true`` (n, 4) of the smooth lens; ``mu_fit`` (n, 4) the
    fitted CAB's |mu| and ``hess_min`` (n,) the smallest whitened Hessian eigenvalue at the fit
    (NaN where not recorded); ``snr_arc`` (n,); ``ids`` the task ids.
    ``sigma_s``, ``c``, ``pcc``, ``pcc_12`` (module docstring) over the
    ``used`` fits (certified ones if the fits were certified, else converged ones);
    ``sigma_mad``: 1.4826 x the median |S| about 0 (robust to the tails); ``settings``."""

    errors: np.ndarray
    certified: np.ndarray
    converged: np.ndarray
    mu_true: np.ndarray
    lambda_tan_true: np.ndarray
    snr_arc: np.ndarray
    ids: tuple[str, ...]
    settings: dict
    mu_fit: np.ndarray | None = None
    hess_min: np.ndarray | None = None

    @property
    def used(self) -> np.ndarray:
        ok = np.all(np.isfinite(self.errors), axis=1)
        return ok & (self.certified if self.settings.get("certify") else self.converged)

    @property
    def n_used(self) -> int:
        return int(np.sum(self.used))

    @property
    def not_used(self) -> tuple[str, ...]:
        """Ids of the mocks left out of the estimates (failed, unconverged or uncertified)."""
        return tuple(i for i, u in zip(self.ids, self.used, strict=True) if not u)

    @functools.cached_property
    def _estimate(self) -> tuple[float, float]:
        if self.n_used == 0:
            return float("nan"), float("nan")
        return systematic_covariance(self.errors[self.used])

    @property
    def sigma_s(self) -> float:
        return self._estimate[0]

    @property
    def c(self) -> float:
        return self._estimate[1]

    @property
    def pcc(self) -> float:
        s, c = self._estimate
        return float(np.sign(c) * c**2 / s**2) if s > 0 else float("nan")

    @property
    def pcc_12(self) -> float:
        return 0.5 * self.pcc

    @property
    def sigma_mad(self) -> float:
        e = self.errors[self.used]
        return float(1.4826 * np.median(np.abs(e))) if e.size else float("nan")

    @property
    def paper(self) -> tuple[float, float]:
        """The paper's (sigma_s, PCC) for this set-up's row of Table sys_uncert (NaN if none)."""
        st = self.settings
        key = (round(st["cutout_size"] * st["pixel_scale"], 2), round(st["psf_sigma"] * 1e3),
               round(st["pixel_scale"] * 1e3), st["case"], st.get("deflector", "sie"))
        return PAPER_SYS.get(key, (float("nan"), float("nan")))

    def bootstrap(self, n_boot: int = 1000, seed: int = 0) -> tuple[float, float]:
        """Bootstrap standard deviations over mocks of ``(sigma_s, pcc)``."""
        e = self.errors[self.used]
        if len(e) < 2:
            return float("nan"), float("nan")
        rng = np.random.default_rng(seed)
        out = []
        for _ in range(n_boot):
            b = e[rng.integers(0, len(e), len(e))]
            s, c = systematic_covariance(b)
            out.append((s, np.sign(c) * c**2 / s**2 if s > 0 else np.nan))
        out = np.asarray(out)
        return float(np.nanstd(out[:, 0])), float(np.nanstd(out[:, 1]))

    def summary(self, n_boot: int = 1000, seed: int = 0) -> dict:
        """The row of a calibration table (JSON-ready; bootstrap errors of ``n_boot``)."""
        ds, dp = self.bootstrap(n_boot, seed)
        paper = self.paper
        return {**{k: self.settings.get(k) for k in ("case", "cutout_size", "pixel_scale",
                                                      "psf_sigma", "deflector", "p_min",
                                                      "images", "solver")},
                "n_mocks": len(self.ids), "n_used": self.n_used,
                "n_certified": int(np.sum(self.certified)),
                "n_converged": int(np.sum(self.converged)),
                "sigma_s": self.sigma_s, "sigma_s_err": ds, "pcc": self.pcc, "pcc_err": dp,
                "pcc_12": self.pcc_12, "c": self.c, "sigma_mad": self.sigma_mad,
                "median_snr_arc": float(np.median(self.snr_arc)) if len(self.snr_arc) else None,
                "paper_sigma_s": paper[0], "paper_pcc": paper[1],
                "not_used": list(self.not_used)}

    def plot_vs_magnification(self, path: str | Path | None = None):
        """|S_ij| against max(|mu_i|, |mu_j|) (true), certified fits filled, the others open;
        returns the figure (saved to ``path`` if given)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from jaxcab.stats import PAIRS

        fig, ax = plt.subplots(figsize=(5.5, 4))
        mu = np.abs(self.mu_true)
        for a, (i, j) in enumerate(PAIRS):
            m = np.maximum(mu[:, i], mu[:, j])
            s = np.abs(self.errors[:, a])
            ax.scatter(m[self.used], s[self.used], s=8, color=f"C{a}", label=f"F{i}{j}")
            ax.scatter(m[~self.used], s[~self.used], s=8, facecolors="none",
                       edgecolors=f"C{a}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.axhline(self.paper[0], color="k", ls="--", lw=0.8, label="paper sigma_s")
        ax.set_xlabel("max |mu| of the pair (true)")
        ax.set_ylabel("|S_ij| = |F_true - F_hat|")
        ax.legend(fontsize=7, ncol=2)
        ax.set_title(f"sigma_s = {self.sigma_s:.3g} on {self.n_used} fits", fontsize=9)
        fig.tight_layout()
        if path is not None:
            save_figure(fig, path)
        return fig


def calibration_from_results(results: list[dict], settings: dict | None = None) -> Calibration:
    """The :class:`Calibration` of campaign task records with CAB fits (one group)."""
    rows = [r for r in results if "cab" in r.get("fits", {})]
    if not rows:
        raise ValueError("no task record with a CAB fit")
    nan6 = [np.nan] * 6

    def s_of(r):
        cab = r["fits"]["cab"]
        fp = np.array([np.nan if v is None else float(v) for v in cab["F_pred"]] or nan6)
        per = cab.get("per_realization") or []
        if not np.all(np.isfinite(fp)) and len(per) == 1:
            # one realisation: its fit is the estimate, judged here by the certificate
            fp = np.array([np.nan if v is None else float(v) for v in per[0]])
        return np.asarray(r["F_true"], float) - fp

    def certified(r):  # the rule of jaxcab.fit.certify, from the recorded numbers
        cab = r["fits"]["cab"]
        if cab.get("hess_min") is None:
            return bool(np.all(cab.get("certified") or False))
        return all(Certificate(loss, g, h_lo, h_hi).certified for loss, g, h_lo, h_hi in
                   zip(cab["loss"], cab["grad_norm"], cab["hess_min"], cab["hess_max"],
                       strict=True))

    if settings is None:
        r0 = rows[0]
        st = r0["settings"]
        cab = r0["fits"]["cab"]
        settings = {"case": r0["case"], "cutout_size": st["cutout_size"],
                    "pixel_scale": st["pixel_scale"], "psf_sigma": st["psf_sigma"],
                    "deflector": cab.get("deflector", "sie"), "p_min": r0.get("p_min_target"),
                    "images": cab.get("images", "noisy"), "solver": cab.get("solver", "bfgs"),
                    "certify": cab.get("certified") is not None}
    return Calibration(
        errors=np.array([s_of(r) for r in rows]),
        certified=np.array([certified(r) for r in rows]),
        converged=np.array([bool(r["fits"]["cab"]["converged"]) for r in rows]),  # as fitted
        mu_true=np.array([r.get("mu_true", [np.nan] * 4) for r in rows], float),
        lambda_tan_true=np.array([r.get("lambda_tan_true", [np.nan] * 4) for r in rows],
                                 float),
        snr_arc=np.array([r["snr_arc"] for r in rows], float),
        ids=tuple(r["id"] for r in rows), settings=settings,
        mu_fit=np.array([(r["fits"]["cab"].get("magnifications") or [[np.nan] * 4])[0]
                         for r in rows], float),
        hess_min=np.array([(r["fits"]["cab"].get("hess_min") or [np.nan])[0] for r in rows],
                          float))


def calibration_spec(case: str = "baseline", n_mocks: int = 100, seed: int = 0, *,
                     cutout_size: int = 40, pixel_scale: float = 0.05, psf_sigma: float = 0.08,
                     cab: str = "sie", p_min: float = 5e5, supersampling: int = 1,
                     images: str = "noisy", solver: str = "bfgs", max_steps: int = 1000,
                     certify: bool = True, polish: str = "levenberg_marquardt",
                     source_size_scale: float = 1.0, sersic_core: float | str = 0.0,
                     name: str = "calibration") -> str:
    """The campaign spec (TOML text) of :func:`calibrate_systematics`'s arguments."""
    n_pix = int(round(200 * 0.05 / pixel_scale))
    label = (f"c{cutout_size * pixel_scale:g}-psf{psf_sigma * 1e3:g}-pix{pixel_scale * 1e3:g}"
             f"-{case}-{cab}-pmin{p_min:g}-{images}"
             + ("" if source_size_scale == 1.0 else f"-size{source_size_scale:g}")
             + ("" if sersic_core == 0.0 else
                f"-core{sersic_core if isinstance(sersic_core, str) else f'{sersic_core:g}'}"))
    return "\n".join([
        f'name = "{name}"',
        f'description = "CAB systematics calibration ({label})"',
        "[fit]",
        'methods = ["cab"]',
        "n_realizations = 1",
        f"max_steps = {int(max_steps)}",
        'cab_init = "truth"',
        "sample = false",
        f'cab_deflector = "{cab}"',
        f"certify = {'true' if certify else 'false'}",
        f'solver = "{solver}"',
        f'polish = "{polish}"',
        f'cab_images = "{images}"',
        *([] if sersic_core == 0.0 else
          [f"cab_sersic_core = {json.dumps(sersic_core)}"]),
        # no budget enters a calibration's numbers; pinned so that the task ids do not move
        # with the library's default budget
        "sigma_s = 0.03",
        "pcc = 0.24",
        "[[group]]",
        f'label = "{label}"',
        'suite = "high_snr"',
        f'case = "{case}"',
        f"n = {int(n_mocks)}",
        f"seed = {int(seed)}",
        f"p_min = {float(p_min)!r}",
        "[group.mock]",
        f"cutout_size = {int(cutout_size)}",
        f"pixel_scale = {float(pixel_scale)!r}",
        f"psf_sigma = {float(psf_sigma)!r}",
        f"n_pix = {n_pix}",
        f"supersampling = {int(supersampling)}",
        *([] if source_size_scale == 1.0 else [f"source_size_scale = {source_size_scale!r}"]),
        "",
    ])


def calibrate_systematics(case: str = "baseline", n_mocks: int = 100, seed: int = 0, *,
                          cutout_size: int = 40, pixel_scale: float = 0.05,
                          psf_sigma: float = 0.08, cab: str = "sie", p_min: float = 5e5,
                          supersampling: int = 1, images: str = "noisy", solver: str = "bfgs",
                          max_steps: int = 1000, certify: bool = True,
                          polish: str = "levenberg_marquardt", source_size_scale: float = 1.0,
                          sersic_core: float | str = 0.0, out: str | Path | None = None,
                          client=None, n_workers: int = 1,
                          progress: bool = True) -> Calibration:
    """Calibrate the CAB's systematic error for a set-up (module docstring): ``n_mocks``
    high-SNR mocks of ``case`` (``"baseline"``, ``"multipoles_physical"``, ``"subhalo"``:
    Sérsic hosts, ``p_min`` the lensing information P_min of the draw, Appendix C) observed
    with ``cutout_size`` (pixels), ``pixel_scale`` (arcsec; the frame keeps 10" a side),
    ``psf_sigma`` (arcsec), ``supersampling``, hosts scaled in size by ``source_size_scale``;
    each fitted once by the CAB deflector ``cab`` (``"sie"`` | ``"sis"`` | ``"tan3"``)
    from the true CAB quantities with ``solver`` and ``max_steps`` and the source Sérsic's
    soft core ``sersic_core`` (:func:`~jaxcab.fit.cab.fit_cab`'s), then ``polish`` (a
    least-squares method, or ``"none"``) where that stopped with a large
    gradient (:class:`~jaxcab.fit.optimise.BFGSOptions`), certified (``certify``).
    ``images``: ``"noisy"`` (one noise realisation) or
    ``"noiseless"`` (the mock's model, the data's variance: the bias alone). ``out``: the
    campaign folder (resumed if it exists; default ``calibrations/<label>``); ``client`` a
    Dask client, else ``n_workers`` local processes. Returns a :class:`Calibration`, also
    written to ``out/calibration.json``."""

    kw = dict(cutout_size=cutout_size, pixel_scale=pixel_scale, psf_sigma=psf_sigma, cab=cab,
              p_min=p_min, supersampling=supersampling, images=images, solver=solver,
              max_steps=max_steps, certify=certify, polish=polish,
              source_size_scale=source_size_scale, sersic_core=sersic_core)
    spec = parse_spec(calibration_spec(case, n_mocks, seed, **kw))
    out = Path("calibrations") / spec.tasks[0].group if out is None else Path(out)
    run_campaign(spec, out, client=client, n_workers=n_workers, progress=progress)
    cal = load_calibration(out, case, n_mocks, seed, **kw)
    write_text_atomic(out / "calibration.json", json.dumps(cal.summary(), indent=1,
                                                           default=float))
    return cal


def load_calibration(out: str | Path, case: str = "baseline", n_mocks: int = 100,
                     seed: int = 0, **options) -> Calibration:
    """The :class:`Calibration` of the mocks of :func:`calibrate_systematics` (same
    arguments; ``options`` its keywords) finished so far in the campaign folder ``out``,
    without fitting anything (e.g. while the run goes on)."""
    spec = parse_spec(calibration_spec(case, n_mocks, seed, **options))
    ids = {t.id for t in spec.tasks}
    defaults = {k: p.default for k, p in inspect.signature(calibration_spec).parameters.items()
                if p.default is not inspect.Parameter.empty}
    settings = {**defaults, **options, "case": case, "n_mocks": n_mocks, "seed": seed,
                "deflector": options.get("cab", defaults["cab"])}
    settings.pop("name", None)
    return calibration_from_results(Store(out).results(ids), settings)
