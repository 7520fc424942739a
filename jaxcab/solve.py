"""Lens equation solver, critical curves and caustics of any jaxcab lens.

Conventions: angles in arcsec; the lensing Jacobian is ``A = 1 - d alpha / d theta`` (see
:mod:`jaxcab.lensing`), ``mu = 1 / det A``. On a critical curve det A = 0; writing the
eigenvalues of the symmetric part of A as ``lambda_t = 1 - kappa - gamma`` and
``lambda_r = 1 - kappa + gamma`` (gamma >= 0 the shear modulus), the *tangential* critical
curve is where lambda_t = 0 and the *radial* one where lambda_r = 0. Caustics are the
critical curves mapped to the source plane.

The heavy lifting is done by a few ``eqx.filter_jit`` kernels that take the lens as an
argument, so a new lens of the same structure (same profile types, same static fields)
reuses the compiled code. The host-side steps (selecting candidates, deduplication, contour
tracing) are plain numpy; the results are numpy arrays and are not differentiable (the
image positions are found by a discrete search; differentiate them, if needed, by the
implicit-function theorem at the returned roots).
"""

from __future__ import annotations

import dataclasses
import warnings

import contourpy
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from jaxcab import lensing
from jaxcab.mass.base import CompositeLens, LensProfile, StackedLens

Coord = Float[ArrayLike, "*shape"]
Polygon = Float[ArrayLike, "n 2"]
Mask = Bool[Array, "*shape"]

_DEFAULT_RADIUS = 5.0  # arcsec, search half-width when the lens has no theta_E
_DEFAULT_SCALE = _DEFAULT_RADIUS / 3.0


# ----------------------------------------------------------------------------------------
# results


@dataclasses.dataclass(frozen=True, eq=False)
class Images:
    """Images of a point source, as numpy arrays of shape (n_images,).

    - ``x``, ``y``: image positions (arcsec);
    - ``magnification``: signed mu = 1 / det A (negative for saddle points);
    - ``parity``: sign of det A as int, +1 for minima and maxima of the arrival time,
      -1 for saddle points;
    - ``residual``: |beta(theta) - beta| (arcsec) at each image.
    """

    x: np.ndarray
    y: np.ndarray
    magnification: np.ndarray
    parity: np.ndarray
    residual: np.ndarray

    def __len__(self) -> int:
        return int(self.x.shape[0])


@dataclasses.dataclass(frozen=True, eq=False)
class Curves:
    """Critical curves or caustics: lists of (N, 2) arrays of (x, y) points (arcsec).

    A closed curve repeats its first point at the end. ``tangential`` holds the curves on
    which (or, for caustics, whose pre-images are where) lambda_t = 1 - kappa - gamma = 0,
    ``radial`` those with lambda_r = 1 - kappa + gamma = 0.
    """

    tangential: list[np.ndarray]
    radial: list[np.ndarray]


# ----------------------------------------------------------------------------------------
# the lens's own scales


def _flat_components(lens: LensProfile) -> list[LensProfile]:
    if isinstance(lens, CompositeLens):
        return [c for comp in lens.components for c in _flat_components(comp)]
    if isinstance(lens, StackedLens):
        return [lens.profiles]
    return [lens]


def lens_center(lens: LensProfile) -> tuple[float, float]:
    """Centre of the first component that has scalar ``center_x``/``center_y``, else (0, 0)."""
    for comp in _flat_components(lens):
        cx, cy = getattr(comp, "center_x", None), getattr(comp, "center_y", None)
        if cx is not None and cy is not None and np.ndim(cx) == 0 and np.ndim(cy) == 0:
            return float(cx), float(cy)
    return 0.0, 0.0


def lens_scale(lens: LensProfile) -> float:
    """Characteristic radius: the largest ``theta_E`` of any component (arcsec).

    Falls back to 5/3 arcsec (so that the default search half-width is 5") when no component
    has a ``theta_E`` field.
    """
    values = [
        float(np.max(np.asarray(comp.theta_E)))
        for comp in _flat_components(lens)
        if getattr(comp, "theta_E", None) is not None
    ]
    return max(values) if values else _DEFAULT_SCALE


def _check_grid(name: str, value: int, minimum: int) -> int:
    if not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_positive(name: str, value) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _resolve_center(lens, center) -> np.ndarray:
    c = np.asarray(lens_center(lens) if center is None else center, dtype=float)
    if c.shape != (2,) or not np.all(np.isfinite(c)):
        raise ValueError(f"center must be two finite numbers (x, y), got {center!r}")
    return c


# ----------------------------------------------------------------------------------------
# lens equation: kernels


def _triangle_hits(tri_theta, tri_beta, beta):
    """Triangles (image-plane vertices ``tri_theta``, source-plane ``tri_beta``, shape
    (..., 3, 2)) whose source-plane image contains ``beta``; returns (hit, theta0, orient).

    theta0 is the linear (barycentric) estimate of the image inside the triangle and orient
    the sign of the mapped triangle's orientation relative to the unmapped one (= sign of
    det A for a small triangle).
    """
    b0, b1, b2 = tri_beta[..., 0, :], tri_beta[..., 1, :], tri_beta[..., 2, :]
    d = (b1[..., 1] - b2[..., 1]) * (b0[..., 0] - b2[..., 0]) + (b2[..., 0] - b1[..., 0]) * (
        b0[..., 1] - b2[..., 1]
    )
    ok = d != 0.0
    ds = jnp.where(ok, d, 1.0)
    px, py = beta[0] - b2[..., 0], beta[1] - b2[..., 1]
    l0 = ((b1[..., 1] - b2[..., 1]) * px + (b2[..., 0] - b1[..., 0]) * py) / ds
    l1 = ((b2[..., 1] - b0[..., 1]) * px + (b0[..., 0] - b2[..., 0]) * py) / ds
    l2 = 1.0 - l0 - l1
    eps = -1e-12  # keep points on shared edges (the duplicates are merged later)
    hit = ok & (l0 >= eps) & (l1 >= eps) & (l2 >= eps)
    lam = jnp.stack([l0, l1, l2], axis=-1)[..., None]
    theta0 = jnp.sum(lam * tri_theta, axis=-2)
    t0, t1, t2 = tri_theta[..., 0, :], tri_theta[..., 1, :], tri_theta[..., 2, :]
    d_theta = (t1[..., 1] - t2[..., 1]) * (t0[..., 0] - t2[..., 0]) + (t2[..., 0] - t1[..., 0]) * (
        t0[..., 1] - t2[..., 1]
    )
    return hit, theta0, jnp.sign(d) * jnp.sign(d_theta)


def _cell_triangles(nodes_theta, nodes_beta):
    """Split each cell of node grids (..., m+1, m+1, 2) into two triangles: (..., 2, m, m, 3, 2)."""

    def corners(a):
        c00, c10 = a[..., :-1, :-1, :], a[..., :-1, 1:, :]
        c01, c11 = a[..., 1:, :-1, :], a[..., 1:, 1:, :]
        lower = jnp.stack([c00, c10, c11], axis=-2)
        upper = jnp.stack([c00, c11, c01], axis=-2)
        return jnp.stack([lower, upper], axis=-5)

    return corners(nodes_theta), corners(nodes_beta)


def _shoot(lens, pts):
    bx, by = lensing.ray_shoot(lens, pts[..., 0], pts[..., 1])
    return jnp.stack([bx, by], axis=-1)


def _first_true(mask, k: int):
    """Indices of the first ``k`` True entries of a flat mask (in order), and their count.

    ``lax.top_k`` keeps the lower index among ties; it compiles much faster than
    ``jnp.nonzero(..., size=k)`` on large masks.
    """
    _, idx = jax.lax.top_k(mask.astype(jnp.int8), k)
    return idx, jnp.sum(mask)


def _newton(lens, beta, theta0, n_iter: int, max_step):
    """Damped Newton on beta(theta) = beta from each row of ``theta0`` (m, 2).

    Backtracking as a state machine, so that one iteration costs one evaluation of the
    mapping and its Jacobian: a trial point p + s dp is accepted if it lowers the residual
    (then a new Newton step dp is computed there, s = 1), else s is halved.
    Returns (theta, |residual|, det A at theta).
    """

    def shoot1(p):
        bx, by = lensing.ray_shoot(lens, p[0], p[1])
        b = jnp.stack([bx, by])
        return b, b

    def body(_, state):
        p, rnorm, dp, s, det = state
        trial = p + s * dp
        J, b = jax.jacfwd(shoot1, has_aux=True)(trial)
        r = b - beta
        rn = jnp.sqrt(jnp.sum(r**2))
        accept = jnp.isfinite(rn) & (rn < rnorm) & jnp.all(jnp.isfinite(J))
        d = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
        ok = jnp.isfinite(d) & (d != 0.0)
        step = -jnp.stack([J[1, 1] * r[0] - J[0, 1] * r[1], -J[1, 0] * r[0] + J[0, 0] * r[1]])
        step = jnp.where(ok, step / jnp.where(ok, d, 1.0), 0.0)
        norm = jnp.sqrt(jnp.sum(step**2))
        step = step * jnp.minimum(1.0, max_step / jnp.where(norm > 0.0, norm, 1.0))
        return (
            jnp.where(accept, trial, p),
            jnp.where(accept, rn, rnorm),
            jnp.where(accept, step, dp),
            jnp.where(accept, 1.0, 0.5 * s),
            jnp.where(accept, d, det),
        )

    def run(p0):
        init = (p0, jnp.inf, jnp.zeros(2), 1.0, jnp.nan)
        p, rnorm, _, _, det = jax.lax.fori_loop(0, n_iter, body, init)
        return p, rnorm, det

    return jax.vmap(run)(theta0)


@eqx.filter_jit
def _solve_kernel(
    lens,
    beta,
    center,
    half_width,
    n_grid: int,
    n_refine: int,
    max_cells: int,
    max_candidates: int,
    n_iter: int,
):
    # level 0: triangles of a regular grid
    u = jnp.linspace(-1.0, 1.0, n_grid)
    gx, gy = jnp.meshgrid(center[0] + half_width * u, center[1] + half_width * u)
    nodes = jnp.stack([gx, gy], axis=-1)
    tri_t, tri_b = _cell_triangles(nodes, _shoot(lens, nodes))
    hit0, th0, orient = _triangle_hits(tri_t, tri_b, beta)

    # level 1: cells next to a fold of the mapping (orientation flip in their 3x3
    # neighbourhood), where the linear map of a coarse triangle is wrong and close image
    # pairs hide, are split into n_refine x n_refine sub-cells
    pos = jnp.pad(jnp.any(orient > 0, axis=0), 1)
    neg = jnp.pad(jnp.any(orient < 0, axis=0), 1)
    pos_win = jnp.zeros((n_grid - 1, n_grid - 1), dtype=bool)
    neg_win = pos_win
    for di in range(3):
        for dj in range(3):
            sl = (slice(di, di + n_grid - 1), slice(dj, dj + n_grid - 1))
            pos_win, neg_win = pos_win | pos[sl], neg_win | neg[sl]
    fold = (pos_win & neg_win) | jnp.any(orient == 0, axis=0)
    cells, n_fold = _first_true(fold.ravel(), max_cells)
    ci, cj = cells // (n_grid - 1), cells % (n_grid - 1)
    h = 2.0 * half_width / (n_grid - 1)
    v = jnp.linspace(0.0, h, n_refine + 1)
    sx = gx[ci, cj][:, None, None] + v[None, None, :]
    sy = gy[ci, cj][:, None, None] + v[None, :, None]
    sx, sy = jnp.broadcast_arrays(sx, sy)
    sub = jnp.stack([sx, sy], axis=-1)
    sub_t, sub_b = _cell_triangles(sub, _shoot(lens, sub))
    hit1, th1, _ = _triangle_hits(sub_t, sub_b, beta)
    hit1 = hit1 & (jnp.arange(max_cells) < n_fold)[:, None, None, None]

    hits = jnp.concatenate([hit0.ravel(), hit1.ravel()])
    starts = jnp.concatenate([th0.reshape(-1, 2), th1.reshape(-1, 2)])
    idx, n_hits = _first_true(hits, max_candidates)
    valid = jnp.arange(max_candidates) < n_hits
    theta0 = jnp.where(valid[:, None], starts[idx], center[None, :])
    theta, res, det = _newton(lens, beta, theta0, n_iter, 0.1 * half_width)
    return theta, res, 1.0 / det, valid, n_fold, n_hits


# ----------------------------------------------------------------------------------------
# lens equation: public


def solve_lens_equation(
    lens: LensProfile,
    beta_x: float,
    beta_y: float,
    *,
    search_radius: float | None = None,
    center: tuple[float, float] | None = None,
    n_grid: int = 200,
    n_refine: int = 8,
    tol: float = 1e-10,
    min_magnification: float = 0.0,
    merge_radius: float = 1e-6,
    n_iter: int = 60,
    max_cells: int = 2048,
    max_candidates: int = 64,
) -> Images:
    """All images of a point source at (beta_x, beta_y) (arcsec) found in a search square.

    Method: the square of half-width ``search_radius`` around ``center`` is covered by an
    ``n_grid`` x ``n_grid`` node grid whose cells are split into triangles and ray-shot; every
    triangle whose source-plane image contains beta gives a candidate (its barycentric
    estimate). Cells next to a fold of the mapping (near critical curves and singular
    centres, where close image pairs hide inside one coarse cell) are re-split into
    ``n_refine`` x ``n_refine`` sub-cells and searched again. Each candidate is refined by
    ``n_iter`` damped Newton steps with the autodiff Jacobian (line search: a step is only
    taken if it lowers |beta(theta) - beta|), all candidates at once (vmapped, jitted with the
    lens as argument). Converged roots (residual < ``tol`` arcsec) closer than ``merge_radius``
    are merged; images with |mu| < ``min_magnification`` are dropped.

    What is returned: every image in the search square whose neighbourhood is resolved by the
    grid (image pairs closer than ~2 search_radius / (n_grid n_refine) can be missed, images
    outside the square or near its edge may be missed). Bright images of a galaxy-scale lens
    (near the Einstein ring) are found. Faint central images (e.g. of an EPL with t < 1, at
    radii far below the grid spacing) may or may not be found: pass ``min_magnification``
    (e.g. 1e-2) to keep only bright images. A singular lens's centre is not an image.

    Order: counter-clockwise by the polar angle of the image around ``center``, the angle in
    [0, 2 pi) measured from +x; deterministic for a given lens, source and settings.

    Args:
        lens: any jaxcab lens.
        beta_x, beta_y: source position (arcsec).
        search_radius: half-width of the search square (arcsec); default
            3 theta_E + |beta - center| with theta_E from :func:`lens_scale`.
        center: centre of the search square; default :func:`lens_center`.
        n_grid, n_refine: nodes per side of the coarse grid; sub-cells per side of a
            refined cell.
        tol: acceptance threshold on the source-plane residual (arcsec).
        min_magnification: drop images with |mu| below this.
        merge_radius: roots closer than this (arcsec) are one image.
        n_iter: Newton steps per candidate.
        max_cells, max_candidates: static buffer sizes (a warning is raised if exceeded).

    Returns:
        :class:`Images` (numpy arrays of shape (n_images,)).
    """
    beta = np.array([beta_x, beta_y], dtype=float)
    if beta.shape != (2,) or not np.all(np.isfinite(beta)):
        raise ValueError(f"beta_x, beta_y must be finite scalars, got {beta_x!r}, {beta_y!r}")
    c = _resolve_center(lens, center)
    if search_radius is None:
        search_radius = 3.0 * lens_scale(lens) + float(np.hypot(*(beta - c)))
    half_width = _check_positive("search_radius", search_radius)
    n_grid = _check_grid("n_grid", n_grid, 3)
    n_refine = _check_grid("n_refine", n_refine, 1)
    n_iter = _check_grid("n_iter", n_iter, 1)
    max_cells = _check_grid("max_cells", max_cells, 1)
    max_candidates = _check_grid("max_candidates", max_candidates, 1)
    tol = _check_positive("tol", tol)
    merge_radius = _check_positive("merge_radius", merge_radius)
    if not (np.isfinite(min_magnification) and min_magnification >= 0.0):
        raise ValueError(f"min_magnification must be finite and >= 0, got {min_magnification!r}")

    out = _solve_kernel(
        lens,
        jnp.asarray(beta),
        jnp.asarray(c),
        jnp.asarray(half_width),
        n_grid,
        n_refine,
        max_cells,
        max_candidates,
        n_iter,
    )
    theta, res, mu, valid, n_fold, n_hits = (np.asarray(a) for a in out)
    if n_fold > max_cells:
        warnings.warn(
            f"solve_lens_equation: {int(n_fold)} cells to refine > max_cells={max_cells}; "
            "some close image pairs may be missed",
            RuntimeWarning,
            stacklevel=2,
        )
    if n_hits > max_candidates:
        warnings.warn(
            f"solve_lens_equation: {int(n_hits)} candidates > max_candidates="
            f"{max_candidates}; some images may be missed",
            RuntimeWarning,
            stacklevel=2,
        )

    good = valid & np.isfinite(res) & (res < tol) & np.all(np.isfinite(theta), axis=1)
    good &= np.isfinite(mu)
    order = np.argsort(np.where(good, res, np.inf), kind="stable")
    kept: list[int] = []
    for i in order[: int(good.sum())]:
        if all(np.hypot(*(theta[i] - theta[j])) > merge_radius for j in kept):
            kept.append(i)
    kept_arr = np.array(kept, dtype=int)
    kept_arr = kept_arr[np.abs(mu[kept_arr]) >= min_magnification]
    angle = np.mod(np.arctan2(theta[kept_arr, 1] - c[1], theta[kept_arr, 0] - c[0]), 2 * np.pi)
    kept_arr = kept_arr[np.argsort(angle, kind="stable")]
    m = mu[kept_arr]
    return Images(
        x=theta[kept_arr, 0].copy(),
        y=theta[kept_arr, 1].copy(),
        magnification=m.copy(),
        parity=np.sign(m).astype(int),
        residual=res[kept_arr].copy(),
    )


# ----------------------------------------------------------------------------------------
# critical curves and caustics


@eqx.filter_jit
def _det_grid(lens, center, half_width, n_grid: int):
    u = jnp.linspace(-1.0, 1.0, n_grid)
    xs, ys = center[0] + half_width * u, center[1] + half_width * u
    gx, gy = jnp.meshgrid(xs, ys)
    f_xx, f_xy, f_yx, f_yy = lensing.hessian(lens, gx, gy)
    return xs, ys, (1.0 - f_xx) * (1.0 - f_yy) - f_xy * f_yx


def _det_and_eigen(lens, p):
    f_xx, f_xy, f_yx, f_yy = lensing.hessian(lens, p[0], p[1])
    det = (1.0 - f_xx) * (1.0 - f_yy) - f_xy * f_yx
    kappa = 0.5 * (f_xx + f_yy)
    g1, g2 = 0.5 * (f_xx - f_yy), 0.5 * (f_xy + f_yx)
    gamma = jnp.sqrt(g1**2 + g2**2)
    return det, 1.0 - kappa - gamma, 1.0 - kappa + gamma


@eqx.filter_jit
def _refine_critical(lens, pts, max_step, n_iter: int):
    """Newton steps along grad det A, each point (m, 2) moving normal to the curve."""

    def det1(p):
        return _det_and_eigen(lens, p)[0]

    def step(p, _):
        d, g = jax.value_and_grad(det1)(p)
        g2 = jnp.sum(g**2)
        ok = jnp.isfinite(d) & jnp.isfinite(g2) & (g2 > 0.0)
        dp = jnp.where(ok, -d * g / jnp.where(ok, g2, 1.0), 0.0)
        norm = jnp.sqrt(jnp.sum(dp**2))
        dp = dp * jnp.minimum(1.0, max_step / jnp.where(norm > 0.0, norm, 1.0))
        return p + dp, None

    refined = jax.vmap(lambda p: jax.lax.scan(step, p, None, length=n_iter)[0])(pts)
    det, lam_t, lam_r = jax.vmap(lambda p: _det_and_eigen(lens, p))(refined)
    return refined, det, lam_t, lam_r, _shoot(lens, refined)


def _bucket(n: int, minimum: int = 1024) -> int:
    return max(minimum, 1 << int(np.ceil(np.log2(max(n, 1)))))


def _curves_and_caustics(lens, extent, center, n_grid, tol, n_iter):
    c = _resolve_center(lens, center)
    half_width = _check_positive("extent", 2.5 * lens_scale(lens) if extent is None else extent)
    n_grid = _check_grid("n_grid", n_grid, 3)
    n_iter = _check_grid("n_iter", n_iter, 1)
    tol = _check_positive("tol", tol)
    xs, ys, det = (
        np.asarray(a) for a in _det_grid(lens, jnp.asarray(c), jnp.asarray(half_width), n_grid)
    )
    z = np.ma.masked_invalid(det)
    lines = contourpy.contour_generator(x=xs, y=ys, z=z).lines(0.0)
    lines = [np.asarray(line, dtype=float) for line in lines if len(line) >= 3]
    empty = Curves([], [])
    if not lines:
        return empty, empty
    sizes = [len(line) for line in lines]
    allpts = np.concatenate(lines)
    m = _bucket(len(allpts))
    padded = np.concatenate([allpts, np.repeat(allpts[:1], m - len(allpts), axis=0)])
    h = 2.0 * half_width / (n_grid - 1)
    out = _refine_critical(lens, jnp.asarray(padded), jnp.asarray(2.0 * h), n_iter)
    refined, d, lam_t, lam_r, beta = (np.asarray(a)[: len(allpts)] for a in out)
    crit = Curves([], [])
    caus = Curves([], [])
    start = 0
    for size in sizes:
        sl = slice(start, start + size)
        start += size
        ok = np.isfinite(d[sl]) & (np.abs(d[sl]) < tol)
        ok &= np.hypot(*(refined[sl] - allpts[sl]).T) <= 2.0 * h
        # curves that do not converge come from discontinuities (e.g. a grid node at a
        # singular centre, where the Jacobian is set to 1): they are not critical curves
        if ok.sum() < max(3, 0.5 * size):
            continue
        closed = np.allclose(allpts[sl][0], allpts[sl][-1])
        pts, bpts = refined[sl][ok], beta[sl][ok]
        if closed and not np.array_equal(pts[0], pts[-1]):
            pts, bpts = np.vstack([pts, pts[:1]]), np.vstack([bpts, bpts[:1]])
        tangential = np.sum(np.abs(lam_t[sl][ok]) <= np.abs(lam_r[sl][ok])) * 2 >= ok.sum()
        (crit.tangential if tangential else crit.radial).append(pts)
        (caus.tangential if tangential else caus.radial).append(bpts)
    return crit, caus


def critical_curves_and_caustics(
    lens: LensProfile,
    *,
    extent: float | None = None,
    center: tuple[float, float] | None = None,
    n_grid: int = 256,
    tol: float = 1e-8,
    n_iter: int = 8,
) -> tuple[Curves, Curves]:
    """Critical curves (det A = 0) in the square of half-width ``extent`` around ``center``,
    and the caustics, their images in the source plane (same order and classification).

    det A is evaluated on an ``n_grid`` x ``n_grid`` grid (autodiff Hessian), its zero contour
    traced by marching squares (contourpy), and each contour point moved by ``n_iter`` Newton
    steps along grad det A until |det A| < ``tol`` (points that do not converge are dropped;
    contours that mostly do not converge, e.g. around a grid node that sits on a singular
    centre, are dropped). Each curve is classified tangential or radial by which eigenvalue,
    lambda_t = 1 - kappa - gamma or lambda_r = 1 - kappa + gamma, vanishes on most of its
    points.

    Curves smaller than the grid spacing are not found: the radial critical curve of a
    singular isothermal profile degenerates to its centre and is not returned, that of a
    shallow EPL (t < 1) only if its radius exceeds ~2 grid cells. Curves leaving the square
    are returned open. The tangential caustic of a singular isothermal sphere degenerates to
    a point.

    Args:
        extent: half-width (arcsec); default 2.5 theta_E (:func:`lens_scale`).
        center: default :func:`lens_center`.

    Returns:
        (critical curves, caustics), two :class:`Curves` of (N, 2) arrays.
    """
    return _curves_and_caustics(lens, extent, center, n_grid, tol, n_iter)


def critical_curves(
    lens: LensProfile,
    *,
    extent: float | None = None,
    center: tuple[float, float] | None = None,
    n_grid: int = 256,
    tol: float = 1e-8,
    n_iter: int = 8,
) -> Curves:
    """Critical curves only; see :func:`critical_curves_and_caustics`."""
    return _curves_and_caustics(lens, extent, center, n_grid, tol, n_iter)[0]


def caustics(
    lens: LensProfile,
    *,
    extent: float | None = None,
    center: tuple[float, float] | None = None,
    n_grid: int = 256,
    tol: float = 1e-8,
    n_iter: int = 8,
) -> Curves:
    """Caustics only (critical curves ray-shot, classification kept); see
    :func:`critical_curves_and_caustics`."""
    return _curves_and_caustics(lens, extent, center, n_grid, tol, n_iter)[1]


def point_in_caustic(curve: Polygon, beta_x: Coord, beta_y: Coord) -> Mask:
    """Whether source positions lie inside a closed curve, by its winding number.

    ``curve`` is an (N, 2) polygon (closed or not; the last edge back to the first point is
    implied). The nonzero-winding rule is used, so a point inside a self-overlapping loop
    (e.g. a swallowtail) counts as inside. Returns a bool array of the broadcast shape of
    beta_x, beta_y: numpy for concrete inputs, JAX under ``jit`` (traced inputs).
    """
    traced = any(isinstance(a, jax.core.Tracer) for a in (curve, beta_x, beta_y))
    xp = jnp if traced else np
    curve = xp.asarray(curve, dtype=xp.float64)
    if curve.ndim != 2 or curve.shape[1] != 2 or curve.shape[0] < 3:
        raise ValueError(f"curve must have shape (N >= 3, 2), got {curve.shape}")
    bx, by = xp.broadcast_arrays(
        xp.asarray(beta_x, dtype=xp.float64), xp.asarray(beta_y, dtype=xp.float64)
    )
    ang = xp.arctan2(curve[:, 1] - by[..., None], curve[:, 0] - bx[..., None])
    d = xp.diff(xp.concatenate([ang, ang[..., :1]], axis=-1), axis=-1)
    d = xp.mod(d + xp.pi, 2.0 * xp.pi) - xp.pi
    winding = xp.round(xp.sum(d, axis=-1) / (2.0 * xp.pi))
    return winding != 0
