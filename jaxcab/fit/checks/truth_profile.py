"""A diagnostic that uses the truth (mocks only): is a biased CAB prediction the fitter's fault
or the model's?

On the image a CAB fit was made on, refit the same set-up from the same start with its six
log flux ratios pinned to the true ones (a penalty of width ``width``), by a least-squares
solver on :meth:`~jaxcab.fit.optimise.Objective.residuals`, and compare the best pinned
loss with the free fit's. ``delta_loss = loss_pinned - loss_free``:

- ``> 0``: every CAB that predicts the true flux ratios fits this image worse than the free
  fit: the likelihood itself prefers the biased prediction (a model error: the CAB's
  extrapolation, the source model);
- ``< 0``: a better optimum exists at the true flux ratios and the free fit missed it (a
  fitter error: a local optimum or a stop on a slope).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from jaxcab.fit._inputs import fit_inputs, realisation
from jaxcab.fit.optimise import loss_function, value_and_grad
from jaxcab.fit.results import CABResult
from jaxcab.mocks.mock import Mock


@dataclasses.dataclass(frozen=True)
class TruthProfile:
    """``loss_free`` (the fit's), ``loss_pinned`` (flux ratios at the truth, penalty
    excluded), ``delta_loss`` (module docstring), ``pin_rms`` (rms of F - F_true left at the
    pinned optimum), ``errors_free`` (6,) S of the free fit, ``converged`` (the pinned
    solve's result), ``num_steps``."""

    loss_free: float
    loss_pinned: float
    pin_rms: float
    errors_free: np.ndarray
    converged: bool
    num_steps: int

    @property
    def delta_loss(self) -> float:
        return self.loss_pinned - self.loss_free

    @property
    def verdict(self) -> str:
        return "model prefers the bias" if self.delta_loss > 0 else "fitter missed an optimum"


def truth_profile(mock: Mock, result: CABResult, images, k: int = 0, *, width: float = 1e-4,
                  max_steps: int = 300) -> TruthProfile:
    """The :class:`TruthProfile` of realisation ``k`` of ``result`` (a :func:`fit_cab` of
    ``mock`` on ``images``, (N_s, ny, nx) or one frame), pinned from the fit's start
    (``result.init``) in its whitened coordinates by a dogleg solver."""
    if not isinstance(mock, Mock):
        raise TypeError(f"truth_profile needs a Mock (it reads the truth), got "
                        f"{type(mock).__name__}")
    images = np.asarray(images, dtype=float)
    images = images[None] if images.ndim == 2 else images
    if not 0 <= k < images.shape[0]:
        raise ValueError(f"k must index the {images.shape[0]} images, got {k}")
    inp = fit_inputs(mock, images=images)
    data = realisation(inp.data, k)
    setup = result.model
    u0 = setup.space.to_unconstrained({n: jnp.asarray(v) for n, v in result.init.items()})
    objective = loss_function(setup, inp.problem, u_ref=u0)
    t_mat = jnp.asarray(result.whiten[0])
    target = jnp.asarray(mock.truth.log_flux_ratios)

    def residuals(z, d):
        u = u0 + t_mat @ z
        f = setup.log_flux_ratios(setup.space.to_constrained(u))
        return jnp.concatenate([objective.residuals(u, d), (f - target) / width])

    sol = optx.least_squares(jax.jit(residuals), optx.Dogleg(rtol=1e-10, atol=1e-10),
                             jnp.zeros(u0.size), data, max_steps=max_steps, throw=False)
    u = u0 + t_mat @ sol.value
    loss = float(value_and_grad(objective, u, data)[0])
    f = np.asarray(setup.log_flux_ratios(setup.space.to_constrained(u)))
    free = float(np.min(result.losses[k]))
    errors = np.asarray(mock.truth.log_flux_ratios) - result.per_realization[k]
    return TruthProfile(free, loss, float(np.sqrt(np.mean((f - np.asarray(target)) ** 2))),
                        errors, bool(sol.result == optx.RESULTS.successful),
                        int(sol.stats["num_steps"]))
