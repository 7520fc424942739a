"""jaxcab's CAB set-up as a lenstronomy (1.14.2) likelihood, for the benchmarks and the referee
(``examples/sys_uncert_referee.py``).

One ``JointLinear`` likelihood with the cutouts as "bands" (``index_lens_model_list``: band k
sees only ``CURVED_ARC_TAN_DIFF`` k and its ``SHIFT`` = alpha0_k = theta_k - beta_q), the
shared ``SERSIC_ELLIPSE`` + ``SHAPELETS`` source and the ``UNLENSED`` point sources solved
jointly (``joint-linear``), GAUSSIAN PSF, supersampling as jaxcab
(``supersampling_convolution=False``). Its non-linear parameters ``v`` (7 n + 7: per image
the five arc quantities and the image position, which is also the arc centre and fixes the
shift; the source's seven) are lenstronomy's own.

To be the *same* likelihood as jaxcab's (not only the same cost), by default
(``faithful=True``):

- each band is the cutout grown by jaxcab's PSF margin (zero data there) with a likelihood
  mask on the cutout, so the extended light is convolved with the light beyond the cutout
  edge as jaxcab does (lenstronomy's ``gaussian_filter`` would otherwise extend the edge);
- jaxcab's Sérsic uses the exact b_n, lenstronomy's b_n = 1.9992 n - 0.3271: the profiles
  are the same function with ``R_len = R_exact (b_approx / b_exact)^n`` (the amplitude, a
  constant factor, is solved linearly), which :meth:`LenstronomyCAB.v_from_params` and
  :meth:`~LenstronomyCAB.params_from_v` apply;
- point sources: lenstronomy interpolates a supersampled PSF
  (``point_source_supersampling_factor``, default 11 here), jaxcab integrates it exactly:
  the one remaining difference, ~1e-4 of the peak.

``faithful=False`` is the old timing set-up (bands = the bare cutouts, R_sersic passed as is).
"""

from __future__ import annotations

import numpy as np

from jaxcab.io.lenstronomy import lens_from_lenstronomy, lens_to_lenstronomy
from jaxcab.light.sersic import b_n_approx, b_n_exact

ARC_KEYS = ("radial_stretch", "tangential_stretch", "curvature", "direction", "dtan_dtan")
CAB_KEYS = ("lambda_rad", "lambda_tan", "s_tan", "phi_tan", "dtan_lambda_tan")


def r_sersic_ratio(n: float) -> float:
    """``R_lenstronomy / R_exact`` of the same Sérsic profile: (b_approx / b_exact)^n."""
    return float((b_n_approx(n) / b_n_exact(n)) ** n)


class LenstronomyCAB:
    """The CAB set-up as a lenstronomy ``JointLinear`` likelihood (see the module docstring),
    with a flat parameter vector ``v`` (7 n + 7,) in lenstronomy's own parameters.

    ``mock``: gives the noise model (``mock.noise.sigma_bkg``, ``t_exp``); ``problem``,
    ``data_k`` ``(n_cut, H, W)``: jaxcab's cutout problem and one data stack; ``model``,
    ``params``: the :class:`~jaxcab.fit.setups.CABModel` and a constrained parameter dict
    (the start, ``v0``)."""

    def __init__(self, mock, problem, data_k: np.ndarray, model, params, *,
                 faithful: bool = True, ps_supersampling: int = 11):
        from lenstronomy.ImSim.MultiBand.joint_linear import JointLinear

        n_cut = problem.n_cutouts
        self.n = n_cut
        self.faithful = faithful
        self.model = model
        self.quasar_source = np.asarray(model.quasar_source)
        self.n_max = int(model.n_max)
        self.source_names = ["SERSIC_ELLIPSE", "SHAPELETS"]
        self._signs = {name: np.asarray(getattr(model, "sign_" + name))
                       for name in ("lambda_rad", "lambda_tan", "s_tan")}
        self.v0 = self.v_from_params(params)
        pix = float(problem.pixel_scale)
        m = int(problem.margin) if faithful else 0
        self.margin = m
        psf = {"psf_type": "GAUSSIAN", "fwhm": 2.0 * np.sqrt(2.0 * np.log(2.0))
               * float(problem.psf.sigma), "truncation": float(problem.psf.truncation)}
        numerics = {"supersampling_factor": problem.supersampling,
                    "supersampling_convolution": False}
        if faithful:
            numerics["point_source_supersampling_factor"] = int(ps_supersampling)
        bands, masks = [], []
        for k, c in enumerate(problem.cutouts):
            img = np.zeros((c.ny + 2 * m, c.nx + 2 * m))
            img[m: m + c.ny, m: m + c.nx] = np.asarray(data_k[k, : c.ny, : c.nx])
            mask = np.zeros_like(img)
            mask[m: m + c.ny, m: m + c.nx] = np.asarray(problem.mask[k, : c.ny, : c.nx])
            kw_data = {"image_data": img,
                       "background_rms": float(mock.noise.sigma_bkg),
                       "exposure_time": float(mock.noise.t_exp),
                       "ra_at_xy_0": float(problem.x_pix[k, 0]) - m * pix,
                       "dec_at_xy_0": float(problem.y_pix[k, 0]) - m * pix,
                       "transform_pix2angle": np.array([[pix, 0.0], [0.0, pix]])}
            bands.append([kw_data, psf, numerics])
            masks.append(mask)
        kwargs_model = {
            "lens_model_list": ["CURVED_ARC_TAN_DIFF", "SHIFT"] * n_cut,
            "index_lens_model_list": [[2 * k, 2 * k + 1] for k in range(n_cut)],
            "source_light_model_list": list(self.source_names),
            "point_source_model_list": ["UNLENSED"],
        }
        self.like = JointLinear(bands, kwargs_model, likelihood_mask_list=masks)
        self.n_calls = 0

    # -------------------------------------------------------------- parameter conversions
    def v_from_params(self, params) -> np.ndarray:
        """jaxcab constrained parameters (dict) -> lenstronomy's vector ``v``."""
        lens = self.model.lens(params)
        arcs = []
        for k in range(self.n):
            names, kws = lens_to_lenstronomy(lens[k])
            if names[0] != "CURVED_ARC_TAN_DIFF" or names[1:] != ["SHIFT"]:
                raise ValueError(f"unexpected lenstronomy entries {names}")
            arcs.append(kws[0])
        v = np.asarray([[a[name] for name in ARC_KEYS] for a in arcs], dtype=float)
        v = v.T.ravel().tolist()  # grouped by quantity
        v += np.asarray(params["ps_x"]).tolist() + np.asarray(params["ps_y"]).tolist()
        e1, e2 = (float(e) for e in np.asarray(params["e_source"]))  # lenstronomy's e1, e2
        cx, cy = (float(c) for c in np.asarray(params["source_center"]))
        n_s = float(params["n_sersic"])
        r = float(params["R_sersic"]) * (r_sersic_ratio(n_s) if self.faithful else 1.0)
        v += [r, n_s, e1, e2, cx, cy, float(params["beta_shapelets"])]
        return np.asarray(v, dtype=float)

    def params_from_v(self, v) -> dict:
        """lenstronomy's vector ``v`` -> jaxcab constrained parameters (dict of numpy arrays;
        the CAB signs are the model's: a ``v`` across a sign change raises)."""
        v = np.asarray(v, dtype=float)
        kw_lens, _, _ = self.kwargs(v)
        cab = {name: [] for name in CAB_KEYS}
        for k in range(self.n):
            lens = lens_from_lenstronomy(["CURVED_ARC_TAN_DIFF", "SHIFT"],
                                         kw_lens[2 * k: 2 * k + 2])
            for name in CAB_KEYS:
                cab[name].append(float(getattr(lens, name)))
        out = {name: np.asarray(vals) for name, vals in cab.items()}
        for name, sign in self._signs.items():
            if not np.all(np.sign(out[name]) == sign):
                raise ValueError(f"{name} changed sign: {out[name]} (model signs {sign})")
        n = self.n
        out["ps_x"], out["ps_y"] = v[5 * n: 6 * n].copy(), v[6 * n: 7 * n].copy()
        r, n_s, e1, e2, cx, cy, beta = v[7 * n:]
        out["R_sersic"] = np.asarray(r / (r_sersic_ratio(n_s) if self.faithful else 1.0))
        out["n_sersic"] = np.asarray(n_s)
        out["e_source"] = np.asarray([e1, e2])
        out["source_center"] = np.asarray([cx, cy])
        out["beta_shapelets"] = np.asarray(beta)
        return out

    def log_flux_ratios(self, v) -> np.ndarray:
        """``[F01, F02, F03, F12, F13, F23]`` = ln|mu_i| - ln|mu_j|, mu = rs ts (the CAB's)."""
        v = np.asarray(v, dtype=float)
        mu = np.log(np.abs(v[: self.n] * v[self.n: 2 * self.n]))
        i, j = np.triu_indices(self.n, 1)
        return mu[i] - mu[j]

    def kwargs(self, v: np.ndarray):
        n = self.n
        arc = v[: 5 * n].reshape(5, n)
        ps_x, ps_y = v[5 * n: 6 * n], v[6 * n: 7 * n]
        r, n_s, e1, e2, cx, cy, beta = v[7 * n:]
        kw_lens = []
        for k in range(n):
            kw_lens.append({"radial_stretch": arc[0, k], "tangential_stretch": arc[1, k],
                            "curvature": arc[2, k], "direction": arc[3, k],
                            "dtan_dtan": arc[4, k], "center_x": ps_x[k],
                            "center_y": ps_y[k]})
            kw_lens.append({"alpha_x": ps_x[k] - self.quasar_source[0],
                            "alpha_y": ps_y[k] - self.quasar_source[1]})
        kw_src = [{"amp": 1.0, "R_sersic": r, "n_sersic": n_s, "e1": e1, "e2": e2,
                   "center_x": cx, "center_y": cy},
                  {"amp": np.ones((self.n_max + 1) * (self.n_max + 2) // 2),
                   "n_max": self.n_max, "beta": beta, "center_x": cx, "center_y": cy}]
        kw_ps = [{"ra_image": ps_x, "dec_image": ps_y, "point_amp": np.ones(n)}]
        return kw_lens, kw_src, kw_ps

    def log_likelihood(self, v) -> float:
        """lenstronomy's log-likelihood at ``v`` (-1e300 where it is not finite)."""
        self.n_calls += 1
        kw_lens, kw_src, kw_ps = self.kwargs(np.asarray(v, dtype=float))
        logl, _ = self.like.likelihood_data_given_model(kw_lens, kw_src, None, kw_ps)
        return float(logl) if np.isfinite(logl) else -1e300
