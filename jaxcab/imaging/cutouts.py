"""Rectangular cutouts around the quasar images: placement, validation, stacking for vmap.

A :class:`Cutout` is a window of pixel rows ``row0 .. row0 + ny - 1`` and columns
``col0 .. col0 + nx - 1`` of a frame (a :class:`~jaxcab.imaging.grid.PixelGrid`; row = y,
column = x, see ``grid``). The CAB likelihood counts each cutout pixel once, so the cutouts of
one lens must not share a pixel (paper §3.1.3).

:func:`make_cutouts` places square cutouts of ``size`` pixels (default 40 = 2" at 0.05")
centred on the quasar images and, where they overlap (cusps, folds), moves them apart (the
quasar off-centre) and shrinks them, as the paper does; the algorithm is in its docstring.

For a vmapped likelihood, :func:`stack_cutouts` and :func:`stacked_coordinates` give the
cutouts as arrays with a leading cutout axis, padded to a common shape with a mask; one
:func:`~jaxcab.imaging.psf.blur_operator` of the padded shape then serves all cutouts (the
blur matrices depend only on the shape, the supersampling and the margin).
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from jaxcab._checks import is_int
from jaxcab.imaging.grid import PixelGrid


@dataclasses.dataclass(frozen=True)
class Cutout:
    """Pixel window: rows ``row0 .. row0 + ny - 1``, columns ``col0 .. col0 + nx - 1``.

    ``nx`` defaults to ``ny`` (a square of side ``ny``). Frozen and hashable (usable as static
    configuration). Whether it lies on a frame is checked by :func:`validate_cutouts`.
    """

    row0: int
    col0: int
    ny: int
    nx: int | None = None

    def __post_init__(self):
        nx = self.ny if self.nx is None else self.nx
        for name, v in (("row0", self.row0), ("col0", self.col0)):
            if not is_int(v):
                raise ValueError(f"Cutout.{name} must be an integer, got {v!r}")
        for name, v in (("ny", self.ny), ("nx", nx)):
            if not is_int(v) or v < 1:
                raise ValueError(f"Cutout.{name} must be a positive integer, got {v!r}")
        object.__setattr__(self, "row0", int(self.row0))
        object.__setattr__(self, "col0", int(self.col0))
        object.__setattr__(self, "ny", int(self.ny))
        object.__setattr__(self, "nx", int(nx))

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    @property
    def rows(self) -> slice:
        return slice(self.row0, self.row0 + self.ny)

    @property
    def cols(self) -> slice:
        return slice(self.col0, self.col0 + self.nx)

    def on_frame(self, frame: PixelGrid) -> bool:
        return (
            self.row0 >= 0
            and self.col0 >= 0
            and self.row0 + self.ny <= frame.ny
            and self.col0 + self.nx <= frame.nx
        )

    def overlaps(self, other: Cutout) -> bool:
        """Whether the two windows share at least one pixel."""
        return (
            self.row0 < other.row0 + other.ny
            and other.row0 < self.row0 + self.ny
            and self.col0 < other.col0 + other.nx
            and other.col0 < self.col0 + self.nx
        )

    def contains_pixel(self, i: int, j: int) -> bool:
        return self.row0 <= i < self.row0 + self.ny and self.col0 <= j < self.col0 + self.nx

    def grid(self, frame: PixelGrid) -> PixelGrid:
        """The cutout as its own grid (pixel centres identical to the frame's)."""
        return frame.window(self.row0, self.col0, self.ny, self.nx)

    def extract(self, image: Float[ArrayLike, "*b ny nx"]) -> Float[Array, "*b h w"]:
        """The cutout's pixels of a frame image (leading batch axes kept)."""
        return jnp.asarray(image)[..., self.rows, self.cols]


def _quasar_pixels(frame: PixelGrid, x_images, y_images) -> tuple[np.ndarray, np.ndarray]:
    x = np.atleast_1d(np.asarray(x_images, dtype=float))
    y = np.atleast_1d(np.asarray(y_images, dtype=float))
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(
            f"x_images and y_images must be 1-D of one length, got {x.shape}, {y.shape}"
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("image positions must be finite")
    inside = frame.contains(x, y)
    for k in np.flatnonzero(~inside):
        raise ValueError(f"quasar image {k} at ({x[k]:.4f}, {y[k]:.4f}) arcsec is off the frame")
    i, j = frame.arcsec_to_pixel(x, y)
    i = np.clip(np.floor(np.asarray(i) + 0.5).astype(int), 0, frame.ny - 1)
    j = np.clip(np.floor(np.asarray(j) + 0.5).astype(int), 0, frame.nx - 1)
    return i, j


def validate_cutouts(
    frame: PixelGrid,
    cutouts: Sequence[Cutout],
    x_images: ArrayLike | None = None,
    y_images: ArrayLike | None = None,
) -> None:
    """Raise ``ValueError`` naming the culprit if a cutout is off the frame, two cutouts
    share a pixel, or (when image positions are given) a quasar image is not in its own
    cutout (cutout ``k`` belongs to image ``k``)."""
    cutouts = tuple(cutouts)
    if not cutouts:
        raise ValueError("no cutouts given")
    for k, c in enumerate(cutouts):
        if not isinstance(c, Cutout):
            raise ValueError(f"cutout {k} is not a Cutout: {c!r}")
        if not c.on_frame(frame):
            raise ValueError(f"cutout {k} {c} is (partly) off the {frame.ny}x{frame.nx} frame")
    for (a, ca), (b, cb) in itertools.combinations(enumerate(cutouts), 2):
        if ca.overlaps(cb):
            raise ValueError(f"cutouts {a} and {b} overlap: {ca} and {cb} share pixels")
    if x_images is not None or y_images is not None:
        i, j = _quasar_pixels(frame, x_images, y_images)
        if len(i) != len(cutouts):
            raise ValueError(f"{len(i)} quasar images for {len(cutouts)} cutouts")
        for k, c in enumerate(cutouts):
            if not c.contains_pixel(i[k], j[k]):
                raise ValueError(f"quasar image {k} (pixel {i[k]}, {j[k]}) is not in cutout {k}")


def _bounds(q: int, n_frame: int, size: int, max_off: float) -> tuple[int, int] | None:
    """Allowed range of the window start for a quasar at pixel ``q``: on the frame, quasar
    inside, and (unless the frame edge forbids it) at most ``max_off`` pixels off-centre."""
    lo_in, hi_in = max(0, q - size + 1), min(n_frame - size, q)
    if lo_in > hi_in:
        return None
    centre = q - 0.5 * (size - 1)
    lo, hi = max(lo_in, int(np.ceil(centre - max_off))), min(hi_in, int(np.floor(centre + max_off)))
    return (lo, hi) if lo <= hi else (lo_in, hi_in)


def _relax(p, edges, size, upward: bool):
    """Least solution >= p (``upward``) or greatest <= p of ``p[b] - p[a] >= size`` on the
    DAG ``edges``: longest-path relaxation, ``len(p)`` passes suffice."""
    p = list(p)
    for _ in range(len(p)):
        for a, b in edges:
            if upward:
                p[b] = max(p[b], p[a] + size)
            else:
                p[a] = min(p[a], p[b] - size)
    return p


def _solve_axis(start, bounds, edges, size):
    """Integer window starts ``p`` within ``bounds`` with ``p[b] - p[a] >= size`` for every
    edge ``(a, b)`` (acyclic: ``a``'s quasar is below ``b``'s), near ``start``: the midpoint of
    the least solution above and the greatest below ``start`` (clipped to the feasible box).
    ``None`` if infeasible."""
    lo = [b[0] for b in bounds]
    hi = [b[1] for b in bounds]
    least = _relax(lo, edges, size, upward=True)
    greatest = _relax(hi, edges, size, upward=False)
    if any(least[k] > hi[k] for k in range(len(lo))):
        return None
    x0 = [min(max(s, least[k]), greatest[k]) for k, s in enumerate(start)]
    up = _relax(x0, edges, size, upward=True)
    down = _relax(x0, edges, size, upward=False)
    return [(u + d) // 2 for u, d in zip(up, down, strict=True)]


def _grow(frame, cutouts, qi, qj, size, L, step, max_offset) -> None:
    """Step 5 of :func:`make_cutouts`, in place."""
    for k in range(len(cutouts)):
        others = [c for m, c in enumerate(cutouts) if m != k]
        for Lk in range(size, L, -step):
            b_r = _bounds(qi[k], frame.ny, Lk, max_offset * Lk)
            b_c = _bounds(qj[k], frame.nx, Lk, max_offset * Lk)
            if b_r is None or b_c is None:
                continue
            pref_r, pref_c = qi[k] - Lk // 2, qj[k] - Lk // 2
            fits = [
                (abs(r - pref_r) + abs(c - pref_c), r, c)
                for r in range(b_r[0], b_r[1] + 1)
                for c in range(b_c[0], b_c[1] + 1)
                if not any(Cutout(r, c, Lk).overlaps(o) for o in others)
            ]
            if fits:
                _, r, c = min(fits)
                cutouts[k] = Cutout(r, c, Lk)
                break


def make_cutouts(
    frame: PixelGrid,
    x_images: ArrayLike,
    y_images: ArrayLike,
    size: int = 40,
    min_size: int = 10,
    *,
    shrink_step: int = 2,
    max_offset: float = 0.25,
    grow: bool = True,
) -> tuple[Cutout, ...]:
    """Square, pairwise disjoint cutouts, one per quasar image (in the order of the images).

    Deterministic algorithm (paper §3.1.3: move overlapping cutouts apart, the quasar
    off-centre, and shrink them a few pixels at a time until no pixel is shared):

    1. The quasar pixels ``(i_k, j_k)`` are the pixels containing the images (arcsec); an
       image off the frame, or two images in one pixel, raise ``ValueError``.
    2. For ``L = size, size - shrink_step, ...`` down to ``min_size``: cutout ``k`` is an
       ``L x L`` window whose start may range over the positions that keep it on the frame,
       contain its quasar, and put the quasar at most ``max_offset * L`` pixels from its
       centre on each axis (the frame edge may force more); its preferred start puts the
       quasar at index ``L // 2``.
    3. Two windows are disjoint iff they are separated along rows or along columns, and then
       in the order of their quasars. For every choice of separating axis for the pairs that
       could overlap (at most ``2^6`` for a quad), each axis is a system of difference
       constraints ``p_b - p_a >= L`` within bounds, solved exactly by longest-path relaxation:
       the least solution above the preferred starts and the greatest below, averaged (a
       feasible point). Among the feasible choices the one with the smallest total shift from
       the preferred starts wins (first in enumeration order on ties).
    4. The first (largest) ``L`` with a feasible choice is returned; if none down to
       ``min_size``, ``ValueError``.

    So cutouts shrink only when no move within ``max_offset`` separates them. All loops are
    finite.

    5. ``grow=True`` (default): the paper shrinks only the cutouts that overlap, so each
       cutout in turn (in image order) is then grown back, ``size, size - shrink_step, ...``
       down to ``L``, to the largest square that still contains its quasar within
       ``max_offset`` of its centre, stays on the frame and overlaps no other cutout (start
       nearest the centred one). With ``grow=False`` all cutouts have the same size ``L``.
    """
    for name, v in (("size", size), ("min_size", min_size), ("shrink_step", shrink_step)):
        if not is_int(v) or v < 1:
            raise ValueError(f"{name} must be a positive integer, got {v!r}")
    if min_size > size:
        raise ValueError(f"min_size={min_size} is larger than size={size}")
    if not 0.0 <= max_offset <= 0.5:
        raise ValueError(
            f"max_offset must lie in [0, 0.5] (fraction of the size), got {max_offset}"
        )
    qi, qj = _quasar_pixels(frame, x_images, y_images)
    qi, qj = qi.tolist(), qj.tolist()
    n = len(qi)
    for a, b in itertools.combinations(range(n), 2):
        if qi[a] == qi[b] and qj[a] == qj[b]:
            raise ValueError(
                f"quasar images {a} and {b} fall in the same pixel: no disjoint cutouts"
            )

    for L in range(size, min_size - 1, -shrink_step):
        b_r = [_bounds(q, frame.ny, L, max_offset * L) for q in qi]
        b_c = [_bounds(q, frame.nx, L, max_offset * L) for q in qj]
        if any(b is None for b in b_r + b_c):
            continue  # L larger than the frame
        start_r = [min(max(q - L // 2, b[0]), b[1]) for q, b in zip(qi, b_r, strict=True)]
        start_c = [min(max(q - L // 2, b[0]), b[1]) for q, b in zip(qj, b_c, strict=True)]

        def could_overlap(a, b, L=L, b_r=b_r, b_c=b_c):
            return all(bb[a][0] < bb[b][1] + L and bb[b][0] < bb[a][1] + L for bb in (b_r, b_c))

        pairs = [p for p in itertools.combinations(range(n), 2) if could_overlap(*p)]
        best = None
        for axes in itertools.product("rc", repeat=len(pairs)):
            edges = {"r": [], "c": []}
            for (a, b), ax in zip(pairs, axes, strict=True):
                q = qi if ax == "r" else qj
                if q[a] == q[b]:
                    break  # both windows hold this row (column): cannot separate along it
                edges[ax].append((a, b) if q[a] < q[b] else (b, a))
            else:
                pos_r = _solve_axis(start_r, b_r, edges["r"], L)
                pos_c = None if pos_r is None else _solve_axis(start_c, b_c, edges["c"], L)
                if pos_c is None:
                    continue
                cost = sum(
                    abs(p - s) for p, s in zip(pos_r + pos_c, start_r + start_c, strict=True)
                )
                if best is None or cost < best[0]:
                    best = (cost, pos_r, pos_c)
        if best is not None:
            cutouts = [Cutout(best[1][k], best[2][k], L) for k in range(n)]
            if grow:
                _grow(frame, cutouts, qi, qj, size, L, shrink_step, max_offset)
            return tuple(cutouts)
    raise ValueError(
        f"could not place {n} disjoint cutouts of size >= min_size={min_size} around the quasar "
        f"images (pixels {list(zip(qi, qj, strict=True))}); lower min_size, raise max_offset, "
        "or give the cutouts by hand"
    )


def cutout_mask(frame: PixelGrid, cutouts: Sequence[Cutout]) -> Bool[np.ndarray, "ny nx"]:
    """Boolean frame image, True on the pixels of any cutout."""
    mask = np.zeros(frame.shape, dtype=bool)
    for c in cutouts:
        mask[c.rows, c.cols] = True
    return mask


def padded_shape(cutouts: Sequence[Cutout], pad_to: tuple[int, int] | None) -> tuple[int, int]:
    h = max(c.ny for c in cutouts)
    w = max(c.nx for c in cutouts)
    if pad_to is not None:
        if pad_to[0] < h or pad_to[1] < w:
            raise ValueError(f"pad_to={pad_to} is smaller than the largest cutout ({h}, {w})")
        h, w = int(pad_to[0]), int(pad_to[1])
    return h, w


def stack_cutouts(
    image: Float[ArrayLike, "*b ny nx"],
    cutouts: Sequence[Cutout],
    *,
    pad_to: tuple[int, int] | None = None,
) -> tuple[Float[Array, "*b n h w"], Bool[Array, "n h w"]]:
    """The cutouts' pixels of a frame image (leading batch axes kept, e.g. noise
    realisations) stacked on a cutout axis, zero-padded at the high row/column end to the
    largest cutout (or ``pad_to``); and the mask ``(n, h, w)``, True on real cutout pixels."""
    image = jnp.asarray(image)
    h, w = padded_shape(cutouts, pad_to)
    lead = image.shape[:-2]
    pieces, masks = [], []
    for c in cutouts:
        pad = [(0, 0)] * len(lead) + [(0, h - c.ny), (0, w - c.nx)]
        pieces.append(jnp.pad(c.extract(image), pad))
        m = np.zeros((h, w), dtype=bool)
        m[: c.ny, : c.nx] = True
        masks.append(m)
    return jnp.stack(pieces, axis=-3), jnp.asarray(np.stack(masks))


def stacked_coordinates(
    frame: PixelGrid,
    cutouts: Sequence[Cutout],
    supersampling: int = 1,
    margin: int = 0,
    *,
    pad_to: tuple[int, int] | None = None,
) -> tuple[Float[Array, "n Hs Ws"], Float[Array, "n Hs Ws"]]:
    """Sky coordinates (arcsec) at which to evaluate the light of each cutout: the sub-pixel
    centres of the padded window (the rows/columns of :func:`stack_cutouts`) grown by
    ``margin`` pixels and supersampled, shape ``(n, (h + 2 margin) s, (w + 2 margin) s)``.
    Feed ``blur_operator(psf, PixelGrid(w, h, frame.pixel_scale), s, margin)``."""
    h, w = padded_shape(cutouts, pad_to)
    xs, ys = [], []
    for c in cutouts:
        g = frame.window(c.row0, c.col0, h, w).extended(margin).supersampled(supersampling)
        x, y = g.coordinates()
        xs.append(x)
        ys.append(y)
    return jnp.stack(xs), jnp.stack(ys)


def cutout_pixel_centres(
    frame: PixelGrid, cutouts: Sequence[Cutout], *, pad_to: tuple[int, int] | None = None
) -> tuple[Float[Array, "n w"], Float[Array, "n h"]]:
    """1-D pixel-aligned centre coordinates (``u``, ``v`` of
    :class:`~jaxcab.imaging.grid.PixelGrid`; sky ``x``, ``y`` on an aligned frame) of each
    padded cutout: ``(n, w)`` and ``(n, h)`` (for separable point-source rendering,
    :func:`~jaxcab.imaging.psf.pixel_fractions`; map the sources with ``frame.to_aligned``)."""
    h, w = padded_shape(cutouts, pad_to)
    grids = [frame.window(c.row0, c.col0, h, w) for c in cutouts]
    return jnp.stack([g.u for g in grids]), jnp.stack([g.v for g in grids])


def paste_cutouts(
    stack: Float[ArrayLike, "n h w"], cutouts: Sequence[Cutout], frame: PixelGrid, fill: float = 0.0
) -> Float[np.ndarray, "ny nx"]:
    """Put stacked cutout arrays back into a frame image (``fill`` elsewhere), for plots."""
    stack = np.asarray(stack)
    out = np.full(frame.shape, fill, dtype=stack.dtype)
    for k, c in enumerate(cutouts):
        out[c.rows, c.cols] = stack[k, : c.ny, : c.nx]
    return out
