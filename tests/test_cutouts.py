"""Cutouts: placement without overlap, validation, stacking for vmap."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcab  # noqa: F401  (float64)
from jaxcab.imaging.cutouts import (
    Cutout,
    cutout_mask,
    cutout_pixel_centres,
    make_cutouts,
    paste_cutouts,
    stack_cutouts,
    stacked_coordinates,
    validate_cutouts,
)
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.psf import (
    GaussianPSF,
    blur_operator,
    point_source_basis_xy,
    point_source_image,
    render_surface_brightness,
)

FRAME = PixelGrid(200, 200, 0.05)


def quasar_pixel(frame, x, y):
    i, j = frame.arcsec_to_pixel(x, y)
    return int(np.floor(float(i) + 0.5)), int(np.floor(float(j) + 0.5))


def check_placement(frame, cutouts, x, y, max_offset=0.25):
    """Independent checks of a placement: on the frame, disjoint (pixel counts), each quasar
    in its own cutout and at most max_offset * size off-centre unless at the frame edge."""
    count = np.zeros(frame.shape, dtype=int)
    for k, c in enumerate(cutouts):
        assert c.row0 >= 0 and c.col0 >= 0
        assert c.row0 + c.ny <= frame.ny and c.col0 + c.nx <= frame.nx
        count[c.row0 : c.row0 + c.ny, c.col0 : c.col0 + c.nx] += 1
        i, j = quasar_pixel(frame, x[k], y[k])
        assert c.row0 <= i < c.row0 + c.ny and c.col0 <= j < c.col0 + c.nx
        at_edge = c.row0 == 0 or c.col0 == 0 or c.row0 + c.ny == frame.ny
        at_edge = at_edge or c.col0 + c.nx == frame.nx
        if not at_edge:
            assert abs(i - (c.row0 + 0.5 * (c.ny - 1))) <= max_offset * c.ny + 1e-9
            assert abs(j - (c.col0 + 0.5 * (c.nx - 1))) <= max_offset * c.nx + 1e-9
    assert count.max() <= 1


def random_quad(rng, kind):
    r = rng.uniform(0.9, 1.6)
    phi0 = rng.uniform(0, 2 * np.pi)
    if kind == "cross":
        phi = phi0 + np.arange(4) * np.pi / 2 + rng.normal(0, 0.15, 4)
    elif kind == "cusp":  # three images on an arc, 0.35-0.7" apart
        sep = rng.uniform(0.35, 0.7) / r
        phi = np.array([phi0 - sep, phi0, phi0 + sep, phi0 + np.pi + rng.normal(0, 0.3)])
    else:  # fold: a close pair 0.25-0.5" apart
        sep = rng.uniform(0.25, 0.5) / r
        phi = np.array([phi0, phi0 + sep, phi0 + sep / 2 + 2.2, phi0 + sep / 2 - 2.2])
    return r * np.cos(phi), r * np.sin(phi)


def test_cutout_basics():
    c = Cutout(3, 4, 5)
    assert c.shape == (5, 5) and c.rows == slice(3, 8) and c.cols == slice(4, 9)
    d = Cutout(7, 8, 2, 3)
    assert c.overlaps(d) and d.overlaps(c)
    assert not c.overlaps(Cutout(8, 4, 5)) and not c.overlaps(Cutout(3, 9, 5))
    assert c == Cutout(3, 4, 5, 5) and hash(c) == hash(Cutout(3, 4, 5, 5))
    for bad in (
        dict(row0=0, col0=0, ny=0),
        dict(row0=0.5, col0=0, ny=3),
        dict(row0=0, col0=0, ny=3, nx=-1),
    ):
        with pytest.raises(ValueError):
            Cutout(**bad)


def test_isolated_images_get_centred_default_cutouts():
    x = np.array([2.2, -2.2, 0.03, -0.02])
    y = np.array([0.01, 0.04, 2.3, -2.25])
    cutouts = make_cutouts(FRAME, x, y)
    for k, c in enumerate(cutouts):
        i, j = quasar_pixel(FRAME, x[k], y[k])
        assert c.shape == (40, 40) and (c.row0, c.col0) == (i - 20, j - 20)
    check_placement(FRAME, cutouts, x, y)


@pytest.mark.parametrize("kind", ["cross", "cusp", "fold"])
def test_random_configurations_are_disjoint(rng, kind):
    sizes = []
    for _ in range(12):
        x, y = random_quad(rng, kind)
        uniform = make_cutouts(FRAME, x, y, size=40, grow=False)
        check_placement(FRAME, uniform, x, y)
        validate_cutouts(FRAME, uniform, x, y)
        assert len({c.shape for c in uniform}) == 1
        sizes.append(uniform[0].ny)
        # grown back (default): still disjoint and valid, never smaller than the uniform size
        cutouts = make_cutouts(FRAME, x, y, size=40)
        check_placement(FRAME, cutouts, x, y)
        validate_cutouts(FRAME, cutouts, x, y)
        assert all(uniform[0].ny <= c.ny <= 40 for c in cutouts)
        assert make_cutouts(FRAME, x, y, size=40) == cutouts  # deterministic
    if kind != "cross":
        assert min(sizes) < 40  # close images force shrinking


def test_only_overlapping_cutouts_shrink():
    """A close pair shrinks; the two isolated images keep the full size (paper §3.1.3)."""
    d = FRAME.pixel_scale
    x = np.array([-6 * d, 6 * d, 0.0, 0.0])
    y = np.array([0.0, 0.0, 2.5, -2.5])
    cutouts = make_cutouts(FRAME, x, y, size=40)
    check_placement(FRAME, cutouts, x, y)
    assert cutouts[0].ny < 40 and cutouts[1].ny < 40
    assert cutouts[2].ny == 40 and cutouts[3].ny == 40
    assert all(c.ny == cutouts[0].ny for c in make_cutouts(FRAME, x, y, size=40, grow=False))


def test_close_pair_moves_before_shrinking():
    """Two images 36 px apart: 40 px cutouts fit by moving the quasars off-centre."""
    d = FRAME.pixel_scale
    x = np.array([-18 * d, 18 * d, 0.0, 0.0])
    y = np.array([0.0, 0.0, 2.5, -2.5])
    cutouts = make_cutouts(FRAME, x, y, size=40)
    assert all(c.ny == 40 for c in cutouts)
    check_placement(FRAME, cutouts, x, y)
    assert cutouts[0].col0 + 40 <= cutouts[1].col0


def test_image_near_frame_edge():
    frame = PixelGrid(60, 60, 0.05)
    x = np.array([-1.45, 1.0, 0.0, 0.3])
    y = np.array([1.42, -1.0, 0.0, -1.4])
    cutouts = make_cutouts(frame, x, y, size=20)
    check_placement(frame, cutouts, x, y)
    assert cutouts[0].row0 + cutouts[0].ny == 60 and cutouts[0].col0 == 0


def test_impossible_configurations_raise():
    d = FRAME.pixel_scale
    with pytest.raises(ValueError, match="same pixel"):
        make_cutouts(FRAME, [0.0, 0.001, 1.0], [0.0, 0.001, 1.0])
    with pytest.raises(ValueError, match="could not place"):
        make_cutouts(FRAME, [0.0, 2 * d, 1.0], [0.0, 0.0, 1.0], min_size=20)
    with pytest.raises(ValueError, match="off the frame"):
        make_cutouts(FRAME, [0.0, 6.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="min_size"):
        make_cutouts(FRAME, [0.0, 1.0], [0.0, 0.0], size=10, min_size=12)
    # three images in a 3-pixel row cannot be separated by windows of >= 4 pixels at 25%
    # offset; the search still ends
    with pytest.raises(ValueError, match="could not place"):
        make_cutouts(FRAME, [0.0, d, 2 * d], [0.0, 0.0, 0.0], size=40, min_size=4, shrink_step=1)


def test_validate_user_cutouts():
    x, y = np.array([-1.0, 1.0]), np.array([0.0, 0.0])
    good = (Cutout(80, 60, 40), Cutout(80, 100, 40))
    validate_cutouts(FRAME, good, x, y)
    with pytest.raises(ValueError, match="cutout 1 .* off the"):
        validate_cutouts(FRAME, (good[0], Cutout(80, 170, 40)))
    with pytest.raises(ValueError, match="cutout 0 .* off the"):
        validate_cutouts(FRAME, (Cutout(-1, 60, 40), good[1]))
    with pytest.raises(ValueError, match="cutouts 0 and 1 overlap"):
        validate_cutouts(FRAME, (good[0], Cutout(80, 99, 40)))
    with pytest.raises(ValueError, match="quasar image 1"):
        validate_cutouts(FRAME, (good[0], Cutout(80, 121, 40)), x, y)
    with pytest.raises(ValueError, match="2 quasar images for 1"):
        validate_cutouts(FRAME, good[:1], x, y)


def test_stack_extract_mask_and_paste(rng):
    frame = PixelGrid(30, 24)
    image = jnp.asarray(rng.normal(size=(3, *frame.shape)))  # 3 realisations
    cutouts = (Cutout(1, 2, 6), Cutout(10, 12, 4, 7), Cutout(16, 20, 8, 5))
    stack, mask = stack_cutouts(image, cutouts)
    assert stack.shape == (3, 3, 8, 7) and mask.shape == (3, 8, 7)
    for k, c in enumerate(cutouts):
        np.testing.assert_array_equal(stack[:, k, : c.ny, : c.nx], image[:, c.rows, c.cols])
        assert mask[k].sum() == c.ny * c.nx
        assert np.all(np.asarray(stack[:, k])[:, ~np.asarray(mask[k])] == 0)
    pasted = paste_cutouts(stack[0], cutouts, frame, fill=np.nan)
    full_mask = cutout_mask(frame, cutouts)
    np.testing.assert_array_equal(pasted[full_mask], np.asarray(image[0])[full_mask])
    assert np.all(np.isnan(pasted[~full_mask]))
    assert full_mask.sum() == sum(c.ny * c.nx for c in cutouts)
    with pytest.raises(ValueError, match="pad_to"):
        stack_cutouts(image, cutouts, pad_to=(5, 5))


def test_stacked_coordinates_vmapped_model_equals_full_frame(rng):
    """Model of four cutouts from stacked coordinates and one blur operator, vmapped, equals
    the same pixels of the full-frame rendering; so do the point sources."""
    frame = PixelGrid(64, 64)
    psf = GaussianPSF(0.08)
    s, m = 2, 8
    xq = rng.uniform(-1.2, 1.2, 4)
    yq = rng.uniform(-1.2, 1.2, 4)
    cutouts = make_cutouts(frame, xq, yq, size=16, min_size=6, grow=False)
    h = cutouts[0].ny

    def sb(x, y):
        return sum(
            jnp.exp(-((x - a) ** 2 + (y - b) ** 2) / 0.05) for a, b in zip(xq, yq, strict=True)
        )

    full = eqx.filter_jit(render_surface_brightness)(sb, frame, psf, s, m)
    xs, ys = stacked_coordinates(frame, cutouts, s, m)
    assert xs.shape == (4, (h + 2 * m) * s, (h + 2 * m) * s)
    blur = blur_operator(psf, PixelGrid(h, h, frame.pixel_scale), s, m)
    model = eqx.filter_jit(lambda b, x, y: jax.vmap(lambda u, v: b(sb(u, v)))(x, y))(blur, xs, ys)
    ref, _ = stack_cutouts(full, cutouts)
    np.testing.assert_allclose(model, ref, rtol=0, atol=1e-13 * float(full.max()))

    amp = jnp.asarray(rng.uniform(1, 3, 4))
    ps_full = eqx.filter_jit(point_source_image)(psf, frame, xq, yq, amp)
    cx, cy = cutout_pixel_centres(frame, cutouts)

    def ps_cut(x_c, y_c):
        basis = point_source_basis_xy(psf, x_c, y_c, frame.pixel_scale, xq, yq)
        return jnp.tensordot(amp, basis, 1)

    ps_stack = jax.jit(jax.vmap(ps_cut))(cx, cy)
    np.testing.assert_allclose(ps_stack, stack_cutouts(ps_full, cutouts)[0], atol=1e-14)
    for k, c in enumerate(cutouts):
        np.testing.assert_allclose(xs[k].mean(), c.grid(frame).origin[0], atol=1e-12)


def test_pairwise_disjoint_helper_is_not_trivial():
    """The independent check used above does detect a shared pixel."""
    with pytest.raises(AssertionError):
        check_placement(FRAME, (Cutout(80, 60, 40), Cutout(80, 99, 40)), [-1.0, 1.0], [0.0, 0.0])
    check_placement(FRAME, (Cutout(80, 60, 40), Cutout(80, 100, 40)), [-1.0, 1.0], [0.0, 0.0])
