"""The static side of the cutout likelihood: geometry, data, and per-cutout lenses.

- :class:`CutoutProblem` (build it with :func:`make_problem`, once, outside ``jit``): the
  cutouts of a frame stacked and zero-padded to ``(n_cut, H, W)`` with their mask, the
  supersampled margin-extended sub-pixel centres at which the source light is evaluated
  (``(n_cut, (H + 2m) s, (W + 2m) s)``), the one blur that serves every cutout (a
  :class:`~jaxcab.imaging.psf.SeparableBlur` for a :class:`~jaxcab.imaging.psf.GaussianPSF`,
  two small matrices; a :class:`~jaxcab.imaging.pixel_psf.PixelBlur`, FFT convolution, for a
  :class:`~jaxcab.imaging.pixel_psf.PixelPSF`), and the 1-D pixel centres of each cutout for
  the point sources.
- :class:`CutoutData` (:func:`make_data`): the data on those cutouts, one image stack
  ``(n_cut, H, W)`` or a batch of noise realisations ``(n_real, n_cut, H, W)``, with the
  variance used as weights in the linear solve and the noise model of the likelihood.
- :class:`PerCutout` (:func:`per_cutout`): one lens per cutout, a lens whose array fields
  all carry a leading axis ``n_cut`` (the CAB set-up: four ``CurvedArcSIE``); a plain
  :class:`~jaxcab.mass.base.LensProfile` is shared by all cutouts (the macromodel set-up).

Variances, as lenstronomy (``ImageLinearFit.image_linear_solve`` and
``ImageData.log_likelihood``): the linear solve weights the pixels by the inverse of the
*data-based* variance ``C_D = sigma_bkg² + max(data, 0) / t_exp`` (fixed for a data set),
while the likelihood uses the *model-based* ``C_D_model = sigma_bkg² + max(model, 0) / t_exp``
of the solved model. If a noise map (rms) is given instead, lenstronomy uses its square for
both; so does :func:`make_data`.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

from collections.abc import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from jaxcab._checks import is_int
from jaxcab.imaging.cutouts import (
    Cutout,
    cutout_pixel_centres,
    padded_shape,
    stack_cutouts,
    stacked_coordinates,
    validate_cutouts,
)
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel, validate_data, variance
from jaxcab.imaging.pixel_psf import (
    PixelBlur,
    PixelPSF,
    amplitude_box,
    has_psf_variance_map,
    pixel_blur_operator,
)
from jaxcab.imaging.psf import GaussianPSF, SeparableBlur, blur_operator, required_margin
from jaxcab.mass.base import LensProfile


class CutoutProblem(eqx.Module):
    """The geometry of a cutout likelihood (see the module docstring); from :func:`make_problem`.

    Static: ``frame``, ``supersampling``, ``margin``, ``bin_first``. Arrays:
    ``psf``; ``blur``: the PSF of one padded cutout (see :meth:`apply_blur`); ``x``, ``y``
    (sub-pixel centres, arcsec, ``(n_cut, Hs, Ws)``); ``x_pix`` ``(n_cut, W)``, ``y_pix``
    ``(n_cut, H)`` (pixel centres); ``mask`` ``(n_cut, H, W)``, True on real cutout pixels;
    ``windows`` ``(n_cut, 4)`` int, ``(row0, col0, ny, nx)`` of each cutout (:attr:`cutouts`
    gives them as :class:`Cutout`, outside ``jit``); ``amp_boxes`` ``(n_ps, 2)``: None, or
    the frame (column, row) of each point source's amplitude box of the PSF-variance term,
    held fixed (:func:`make_problem`'s ``psf_amplitude_at``).

    The placement of the cutouts is data, not static configuration: two lenses whose cutouts
    have the same padded shape share one compiled likelihood (a campaign compiles once).
    """

    psf: GaussianPSF | PixelPSF
    blur: SeparableBlur | PixelBlur
    x: Float[Array, "n_cut Hs Ws"]
    y: Float[Array, "n_cut Hs Ws"]
    x_pix: Float[Array, "n_cut W"]
    y_pix: Float[Array, "n_cut H"]
    mask: Bool[Array, "n_cut H W"]
    windows: Int[Array, "n_cut 4"]
    frame: PixelGrid = eqx.field(static=True)
    supersampling: int = eqx.field(static=True)
    margin: int = eqx.field(static=True)
    bin_first: bool = eqx.field(static=True)
    amp_boxes: Float[Array, "n_ps 2"] | None = None

    def apply_blur(self, sb: Float[Array, "*b n_cut Hs Ws"]) -> Float[Array, "*b n_cut H W"]:
        """Surface brightness on the sub-pixel grids -> flux per cutout pixel.

        With ``bin_first`` (the default, PSF convolved on the pixel grid as lenstronomy's
        ``supersampling_convolution=False``) the ``s x s`` sub-pixels are averaged first and
        ``blur`` holds the pixel-level matrices ``d G`` (``(H, H + 2m)``, ``(W, W + 2m)``):
        the same linear map as ``K = d G B`` of :func:`~jaxcab.imaging.psf.blur_operator`,
        with ``s²`` times fewer multiplications. Otherwise ``blur`` holds the full
        supersampled matrices (``supersampled_convolution=True``). A
        :class:`~jaxcab.imaging.pixel_psf.PixelBlur` bins (or not) by itself."""
        if isinstance(self.blur, PixelBlur):
            return self.blur(sb)
        if self.bin_first and self.supersampling > 1:
            s = self.supersampling
            *lead, hs, ws = sb.shape
            sb = sb.reshape(*lead, hs // s, s, ws // s, s).mean(axis=(-3, -1))
        return self.blur(sb)

    @property
    def cutouts(self) -> tuple[Cutout, ...]:
        """The cutouts as :class:`Cutout` windows of ``frame`` (concrete arrays only)."""
        return tuple(Cutout(*(int(v) for v in row)) for row in np.asarray(self.windows))

    @property
    def n_cutouts(self) -> int:
        return int(self.mask.shape[0])

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(n_cut, H, W)``: the shape of a data stack."""
        return tuple(self.mask.shape)

    @property
    def n_pixels(self) -> int:
        """Number of real (unpadded) cutout pixels: the pixels of the likelihood (concrete
        arrays only; inside ``jit`` use ``jnp.sum(problem.mask)``)."""
        return int(np.sum(np.asarray(self.mask)))

    @property
    def pixel_scale(self) -> float:
        return self.frame.pixel_scale


def make_problem(
    frame: PixelGrid,
    cutouts: Sequence[Cutout],
    psf: GaussianPSF | PixelPSF,
    supersampling: int = 1,
    margin: int | None = None,
    *,
    supersampled_convolution: bool = False,
    pad_to: tuple[int, int] | None = None,
    psf_amplitude_at: tuple[ArrayLike, ArrayLike] | None = None,
) -> CutoutProblem:
    """Build the :class:`CutoutProblem` of ``cutouts`` (validated: on the frame, disjoint) of
    ``frame``, with the extended light supersampled ``supersampling`` times and traced over a
    margin of ``margin`` pixels (default: the PSF kernel radius, which makes every cutout
    pixel equal to the same pixel of a full-frame rendering). The PSF is fixed here (its
    matrices or kernel are precomputed); cutouts of different sizes are zero-padded to the
    largest.

    ``psf``: a :class:`~jaxcab.imaging.psf.GaussianPSF` (separable matrices, point sources
    integrated exactly over pixels) or a :class:`~jaxcab.imaging.pixel_psf.PixelPSF` (FFT
    convolution, point sources as the bilinearly shifted kernel, lenstronomy's ``PIXEL``).
    ``supersampled_convolution=True`` with a pixel PSF needs ``supersampling`` equal to the
    kernel's ``supersampling_factor`` (otherwise ``ValueError``). ``pad_to``: ``(H, W)``, pad
    the stacks to this shape (at least the largest cutout) instead of the largest cutout,
    so that lenses whose cutouts were shrunk (cusps, folds) share the compiled code of the
    nominal size. ``psf_amplitude_at``: ``(x, y)`` (arcsec) of the point sources in the data
    (a PixelPSF with a variance map only): the PSF-variance term takes each amplitude from
    the data box at that fixed place, not at the model's current position as lenstronomy
    does, whose box jumps by a pixel as a position crosses a pixel edge (a step in the
    likelihood that stalls a gradient fit and breaks finite-difference Hessians)."""
    if not isinstance(frame, PixelGrid):
        raise ValueError(f"frame must be a PixelGrid, got {type(frame).__name__}")
    if not isinstance(psf, GaussianPSF | PixelPSF):
        raise ValueError(f"psf must be a GaussianPSF or a PixelPSF, got {type(psf).__name__}")
    cutouts = tuple(cutouts)
    validate_cutouts(frame, cutouts)
    s = supersampling
    if not is_int(s) or s < 1:
        raise ValueError(f"supersampling must be a positive integer, got {s!r}")
    s = int(s)
    opts = dict(supersampled_convolution=supersampled_convolution)
    h, w = padded_shape(cutouts, pad_to)
    bin_first = not (supersampled_convolution and s > 1)
    grid = PixelGrid(w, h, frame.pixel_scale)
    if isinstance(psf, PixelPSF):
        blur = pixel_blur_operator(psf, grid, s, margin, **opts)
        margin = blur.margin
    else:
        if margin is None:
            margin = required_margin(psf, frame.pixel_scale, s, **opts)
        if bin_first:
            blur = blur_operator(psf, grid, 1, margin)
        else:
            blur = blur_operator(psf, grid, s, margin, supersampled_convolution=True)
    pad = dict(pad_to=(h, w))
    x, y = stacked_coordinates(frame, cutouts, s, margin, **pad)
    x_pix, y_pix = cutout_pixel_centres(frame, cutouts, **pad)
    _, mask = stack_cutouts(jnp.zeros(frame.shape), cutouts, **pad)
    windows = jnp.asarray([(c.row0, c.col0, c.ny, c.nx) for c in cutouts], dtype=jnp.int32)
    boxes = None
    if psf_amplitude_at is not None:
        if not has_psf_variance_map(psf):
            raise ValueError("psf_amplitude_at needs a PixelPSF with a variance_map")
        xa, ya = (np.atleast_1d(np.asarray(v, dtype=float)) for v in psf_amplitude_at)
        if xa.shape != ya.shape or xa.ndim != 1 or not np.all(np.isfinite(xa + ya)):
            raise ValueError("psf_amplitude_at must be two finite 1-D arrays of one length")
        boxes = jnp.stack(amplitude_box(frame, jnp.asarray(xa), jnp.asarray(ya)), axis=-1)
    return CutoutProblem(
        psf, blur, x, y, x_pix, y_pix, mask, windows, frame, s, int(margin), bin_first, boxes
    )


def exclude_pixels(problem: CutoutProblem,
                   excluded: Bool[ArrayLike, "ny nx"]) -> CutoutProblem:
    """``problem`` with the frame pixels where ``excluded`` is True left out of the likelihood
    (the mask is data: no recompilation). The model is still rendered there (the PSF
    blurs light across the boundary). ``ValueError`` for a mask of another shape than the
    frame, or one that leaves a cutout without pixels."""
    ex = np.asarray(excluded)
    if ex.shape != problem.frame.shape or ex.dtype != bool:
        raise ValueError(f"excluded must be a boolean frame mask of shape {problem.frame.shape}, "
                         f"got {ex.dtype} {ex.shape}")
    stack, _ = stack_cutouts(jnp.asarray(ex), problem.cutouts, pad_to=problem.shape[1:])
    mask = np.asarray(problem.mask) & ~np.asarray(stack)
    if np.any(mask.sum(axis=(1, 2)) == 0):
        raise ValueError("excluded leaves a cutout without pixels: cutouts "
                         f"{np.flatnonzero(mask.sum(axis=(1, 2)) == 0).tolist()}")
    return eqx.tree_at(lambda q: q.mask, problem, jnp.asarray(mask))


def problem_for(observed, **kwargs) -> CutoutProblem:
    """:func:`make_problem` of a :class:`~jaxcab.mocks.mock.Mock` or an
    :class:`~jaxcab.observation.Observation` (its frame, cutouts, PSF, supersampling),
    padded to its ``cutout_size`` where it has one (so that the mocks of a suite, shrunk
    cutouts or not, share one compiled likelihood), with the PSF-variance amplitudes taken at
    its image positions (``psf_amplitude_at``) where its PSF has a variance map; ``kwargs``
    go to :func:`make_problem`."""
    size = getattr(observed, "cutout_size", None)
    if size is not None and "pad_to" not in kwargs:
        kwargs["pad_to"] = (int(size), int(size))
    if (has_psf_variance_map(observed.psf) and "psf_amplitude_at" not in kwargs
            and hasattr(observed, "x_images")):
        kwargs["psf_amplitude_at"] = (observed.x_images, observed.y_images)
    return make_problem(observed.frame, observed.cutouts, observed.psf,
                        observed.supersampling, **kwargs)


class CutoutData(eqx.Module):
    """Data on the cutouts of a :class:`CutoutProblem`; build it with :func:`make_data`.

    ``data``: ``(n_cut, H, W)`` or ``(n_real, n_cut, H, W)`` (zero on padded pixels);
    ``solve_variance``: the variance of the linear-solve weights, same shape;
    ``noise``: the noise model of the model-based likelihood variance;
    ``fixed_variance``: None (model-based variance) or the square of a given noise map.
    """

    data: Float[Array, "*n n_cut H W"]
    solve_variance: Float[Array, "*n n_cut H W"]
    noise: NoiseModel
    fixed_variance: Float[Array, "*n n_cut H W"] | None = None

    @property
    def batched(self) -> bool:
        """Whether ``data`` holds a batch of realisations (a leading axis)."""
        return self.data.ndim == 4


def _to_stack(name: str, problem: CutoutProblem, image) -> Array:
    image = jnp.asarray(image, dtype=jnp.float64)
    n_cut, h, w = problem.shape
    if image.ndim in (2, 3) and image.shape[-2:] == problem.frame.shape:
        return stack_cutouts(image, problem.cutouts, pad_to=(h, w))[0]
    if image.ndim in (3, 4) and image.shape[-3:] == (n_cut, h, w):
        return jnp.where(problem.mask, image, 0.0)
    raise ValueError(
        f"{name} of shape {image.shape} is neither a frame image {problem.frame.shape} "
        f"(or a batch of them) nor a cutout stack {(n_cut, h, w)} (or a batch of them)"
    )


def make_data(
    problem: CutoutProblem,
    data: Float[ArrayLike, "*shape"],
    noise: NoiseModel,
    *,
    noise_map: Float[ArrayLike, "*shape"] | None = None,
) -> CutoutData:
    """The :class:`CutoutData` of ``data``: a frame image ``(ny, nx)``, a batch of them
    ``(n, ny, nx)``, or already stacked cutouts ``(n_cut, H, W)`` / ``(n, n_cut, H, W)``.

    Without ``noise_map`` the solve weights use the data-based variance
    ``sigma_bkg² + max(data, 0) / t_exp`` and the likelihood the model-based one (see the
    module docstring). With ``noise_map`` (rms: a frame ``(ny, nx)`` or cutout stack
    ``(n_cut, H, W)``, one for the whole batch, or the shape of ``data``; pixels outside the
    cutouts may be inf), its square is used for both. Raises ``ValueError`` for NaN/inf data,
    a noise map of another shape or not finite and > 0 on the cutout pixels, or a data shape
    that fits neither the frame nor the cutouts. Call it outside jit.
    """
    if not isinstance(noise, NoiseModel):
        raise ValueError(f"noise must be a NoiseModel, got {type(noise).__name__}")
    validate_data(data)
    stack = _to_stack("data", problem, data)
    fixed = None
    if noise_map is None:
        var = variance(stack, noise)
    else:
        try:
            rms = _to_stack("noise map", problem, noise_map)
        except ValueError as err:
            raise ValueError(f"noise map shape {np.shape(noise_map)} does not match data shape "
                             f"{np.shape(data)} ({err})") from None
        inside = np.asarray(rms)[..., np.asarray(problem.mask)]
        if np.any(np.isnan(inside)) or not np.all(inside > 0) or np.any(np.isinf(inside)):
            raise ValueError("noise map must be > 0 and finite on every cutout pixel")
        var = jnp.where(problem.mask, rms**2, 1.0)
        if var.shape != stack.shape:
            if var.ndim > stack.ndim:
                raise ValueError(f"noise map shape {np.shape(noise_map)} does not match data "
                                 f"shape {np.shape(data)}")
            var = jnp.broadcast_to(var, stack.shape)
        fixed = var
    return CutoutData(stack, var, noise, fixed)


# ----------------------------------------------------------------------------- lenses
def _array_leaves(tree) -> list:
    return [leaf for leaf in jax.tree.leaves(tree) if eqx.is_array(leaf)]


class PerCutout(eqx.Module):
    """One lens per cutout: ``lens`` is a lens whose array fields all have a leading axis of
    length ``n_cut`` (cutout ``k`` uses the slice ``k``); build it with :func:`per_cutout`
    or from a model with batched fields (e.g. ``cab_from_lens(lens, x_img, y_img)``).
    The likelihood vmaps the ray shooting over that axis together with the stacked cutouts.
    """

    lens: LensProfile

    def __check_init__(self):
        if not isinstance(self.lens, LensProfile):
            raise ValueError(f"PerCutout.lens must be a LensProfile, got {type(self.lens)}")
        leaves = _array_leaves(self.lens)
        if not leaves:
            raise ValueError("PerCutout.lens has no array fields")
        shapes = [np.shape(leaf) for leaf in leaves]
        if any(len(sh) == 0 for sh in shapes) or len({sh[0] for sh in shapes}) != 1:
            raise ValueError(
                "PerCutout.lens: every array field needs the same leading (cutout) axis, got "
                f"shapes {shapes}"
            )

    @property
    def n(self) -> int:
        """Number of lenses (the length of the leading axis)."""
        return int(np.shape(_array_leaves(self.lens)[0])[0])

    def __getitem__(self, k: int) -> LensProfile:
        """The lens of cutout ``k``."""
        return jax.tree.map(lambda leaf: leaf[k] if eqx.is_array(leaf) else leaf, self.lens)


def per_cutout(lenses: Sequence[LensProfile]) -> PerCutout:
    """Stack one lens per cutout (same type and structure, e.g. four ``CurvedArcSIE``, or
    four ``CurvedArcSIE + Shear`` composites) into a :class:`PerCutout`."""
    lenses = tuple(lenses)
    if not lenses:
        raise ValueError("per_cutout needs at least one lens")
    structures = {jax.tree.structure(lens) for lens in lenses}
    if len(structures) != 1:
        raise ValueError("per_cutout needs lenses of one type and structure (static fields too)")
    for lens in lenses:
        if any(np.ndim(leaf) != 0 for leaf in _array_leaves(lens)):
            raise ValueError("per_cutout needs lenses with scalar fields")
    return PerCutout(jax.tree.map(lambda *leaves: jnp.stack(leaves), *lenses))
