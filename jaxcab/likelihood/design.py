"""Design matrix of the cutout likelihood: lensed, blurred basis images on every cutout.

Column order (the order of the linear amplitudes): the source light's basis
(``source_light.basis``, e.g. the unit-amplitude Sérsic image then the 21 shapelets of
``n_max = 5``), then the lens light's basis if ``source_light`` is a
:class:`~jaxcab.likelihood.lens_light.SourceAndLensLight`, then one column per point source
(each rendered on every cutout). Each column is an image stack ``(n_cut, H, W)`` in flux per
pixel, zero on padded pixels:

- source columns: ``blur(basis(ray_shoot(lens_k, x_k, y_k)))`` on the supersampled,
  margin-extended grid of cutout ``k``, with ``lens_k`` the shared lens or the ``k``-th lens of
  a :class:`~jaxcab.likelihood.problem.PerCutout`; the ray shooting in blocks of sub-pixel
  rows (:func:`ray_shoot_cutouts`), the basis on all cutouts at once (no Python loop);
- lens-light columns: ``blur(lens_light.basis(x_k, y_k))``, unlensed, same grids and PSF;
- point-source columns: the PSF of a unit-flux source at ``(x_j, y_j)`` on each cutout's
  pixels: the Gaussian integrated over pixels (:func:`~jaxcab.imaging.psf.point_source_basis_xy`)
  or the bilinearly shifted pixel kernel
  (:func:`~jaxcab.imaging.pixel_psf.point_source_basis_xy`); a source that lies outside every
  cutout gives a (numerically) zero column, see ``linear``.

``blur`` is the problem's PSF operator: separable matrices for a Gaussian PSF, an FFT
convolution for a pixel PSF (:meth:`~jaxcab.likelihood.problem.CutoutProblem.apply_blur`).
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from jaxcab.imaging import pixel_psf
from jaxcab.imaging.psf import point_source_basis_xy
from jaxcab.lensing import ray_shoot
from jaxcab.light.base import LightProfile
from jaxcab.light.point_source import PointSources
from jaxcab.likelihood.lens_light import SourceAndLensLight, split_light
from jaxcab.likelihood.problem import CutoutProblem, PerCutout
from jaxcab.mass.base import LensProfile

Lens = LensProfile | PerCutout
Light = LightProfile | SourceAndLensLight


def check_lens(problem: CutoutProblem, lens: Lens) -> None:
    """Raise ``ValueError`` if ``lens`` is neither a lens nor a :class:`PerCutout` with one
    lens per cutout. Shapes only: works on tracers."""
    if isinstance(lens, PerCutout):
        if lens.n != problem.n_cutouts:
            raise ValueError(f"PerCutout holds {lens.n} lenses for {problem.n_cutouts} cutouts")
    elif not isinstance(lens, LensProfile):
        raise ValueError(f"lens must be a LensProfile or PerCutout, got {type(lens).__name__}")


BLOCK_POINTS = 4096
"""Target number of sub-pixels per ray-shooting block of :func:`ray_shoot_cutouts`."""


def _rows_per_block(n_rows: int, width: int) -> int:
    """The largest divisor ``k`` of ``n_rows`` with ``k * width <= BLOCK_POINTS`` (>= 1)."""
    fits = [k for k in range(2, n_rows + 1) if n_rows % k == 0 and k * width <= BLOCK_POINTS]
    return max(fits, default=1)


def ray_shoot_cutouts(
    lens: Lens, x: Float[Array, "n_cut Hs Ws"], y: Float[Array, "n_cut Hs Ws"]
) -> tuple[Float[Array, "n_cut Hs Ws"], Float[Array, "n_cut Hs Ws"]]:
    """Source-plane positions of points stacked on a leading cutout axis: through the one
    lens, or through lens ``k`` for cutout ``k`` for a :class:`PerCutout`.

    A ``lax.map`` over the cutouts, then over blocks of rows of about :data:`BLOCK_POINTS`
    points, not a ``vmap``: on a whole supersampled cutout at once a lens such as the EPL
    (its series) is memory-bound (177 ns a point at 47k points vs 75 in blocks), and a loop
    body is a fusion boundary, so the ray-shot coordinates are materialised once. Fused into
    the consumers instead (XLA on CPU fuses the deflection into every basis image computed from
    it, e.g. the 21 shapelets), the deflection was recomputed per basis function: the value of
    the design matrix took 96 ms instead of 7.8 ms (4 CurvedArcSIE cutouts of 40 x 40, s = 1,
    Sérsic + 21 shapelets). The basis images themselves are evaluated on all points at once:
    in row blocks too their reverse mode was ~1.6x slower (CAB likelihood at s = 3)."""
    n_cut, hs, ws = x.shape
    k = _rows_per_block(hs, ws)

    def cutout(lens_k, xk, yk):
        xb, yb = xk.reshape(hs // k, k, ws), yk.reshape(hs // k, k, ws)
        bx, by = jax.lax.map(lambda a: ray_shoot(lens_k, *a), (xb, yb))
        return bx.reshape(hs, ws), by.reshape(hs, ws)

    if isinstance(lens, PerCutout):
        return jax.lax.map(lambda a: cutout(*a), (lens.lens, x, y))
    return jax.lax.map(lambda a: cutout(lens, *a), (x, y))


def source_columns(
    problem: CutoutProblem, lens: Lens, source_light: LightProfile
) -> Float[Array, "n_src n_cut H W"]:
    """The lensed, binned, PSF-convolved basis images of ``source_light`` on every cutout."""
    bx, by = ray_shoot_cutouts(lens, problem.x, problem.y)
    return problem.apply_blur(source_light.basis(bx, by))


def lens_light_columns(
    problem: CutoutProblem, lens_light: LightProfile
) -> Float[Array, "n_ll n_cut H W"]:
    """The unlensed, binned, PSF-convolved basis images of ``lens_light`` on every cutout
    (evaluated at each cutout's own sky coordinates: one global model for all cutouts)."""
    return problem.apply_blur(lens_light.basis(problem.x, problem.y))


def point_source_columns(
    problem: CutoutProblem, point_sources: PointSources
) -> Float[Array, "n_ps n_cut H W"]:
    """Unit-flux images of every point source on every cutout."""
    if isinstance(problem.psf, pixel_psf.PixelPSF):
        basis = pixel_psf.point_source_basis_xy
    else:
        basis = point_source_basis_xy

    u, v = problem.frame.to_aligned(point_sources.x, point_sources.y)  # pixel axes

    def one(xc, yc):
        return basis(problem.psf, xc, yc, problem.pixel_scale, u, v)

    return jnp.swapaxes(jax.vmap(one)(problem.x_pix, problem.y_pix), 0, 1)


def design_matrix(
    problem: CutoutProblem,
    lens: Lens,
    source_light: Light | None,
    point_sources: PointSources | None,
) -> Float[Array, "n_lin n_cut H W"]:
    """All columns (source basis, lens-light basis, then point sources), zero on padded
    pixels. ``source_light``: a light profile, a
    :class:`~jaxcab.likelihood.lens_light.SourceAndLensLight` or None."""
    check_lens(problem, lens)
    source, lens_light = split_light(source_light)
    cols = []
    if source is not None:
        cols.append(source_columns(problem, lens, source))
    if lens_light is not None:
        cols.append(lens_light_columns(problem, lens_light))
    if point_sources is not None:
        cols.append(point_source_columns(problem, point_sources))
    if not cols:
        raise ValueError("nothing to model: source_light and point_sources are both None")
    return jnp.where(problem.mask, jnp.concatenate(cols, axis=0), 0.0)


def n_linear(source_light: Light | None, point_sources: PointSources | None) -> int:
    """Number of linear amplitudes (columns of the design matrix)."""
    n = 0 if source_light is None else source_light.n_linear
    return n + (0 if point_sources is None else point_sources.n_linear)


def render_cutouts(
    problem: CutoutProblem,
    lens: Lens,
    source_light: Light | None,
    point_sources: PointSources | None,
) -> Float[Array, "n_cut H W"]:
    """Model cutouts with the models' own amplitudes (no solve): the design matrix
    contracted with ``source_light.amplitudes`` and ``point_sources.amp``."""
    amps = []
    if source_light is not None:
        amps.append(jnp.atleast_1d(source_light.amplitudes))
    if point_sources is not None:
        amps.append(point_sources.amp)
    columns = design_matrix(problem, lens, source_light, point_sources)
    return jnp.tensordot(jnp.concatenate(amps), columns, axes=1)


def with_amplitudes(
    source_light: Light | None,
    point_sources: PointSources | None,
    amplitudes: Float[Array, " n_lin"],
) -> tuple[Light | None, PointSources | None]:
    """Put solved amplitudes (in design-matrix order) back into the models."""
    n_src = 0 if source_light is None else source_light.n_linear
    if amplitudes.shape[-1] != n_linear(source_light, point_sources):
        raise ValueError(
            f"{amplitudes.shape[-1]} amplitudes for "
            f"{n_linear(source_light, point_sources)} linear parameters"
        )
    src = None if source_light is None else source_light.with_amplitudes(amplitudes[:n_src])
    ps = None if point_sources is None else point_sources.with_amplitudes(amplitudes[n_src:])
    return src, ps
