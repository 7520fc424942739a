"""Deflector (lens) light in the cutout likelihood: unlensed light solved with the source.

:class:`SourceAndLensLight` pairs the lensed source light with the *unlensed* light of the lens
galaxy (e.g. one or more elliptical :class:`~jaxcab.light.sersic.Sersic`). It is passed where
the likelihood takes ``source_light`` (so every fit set-up that returns ``(lens, source_light,
point_sources)`` carries lens light without a new argument), and it behaves like a light model
with ``n_linear = source.n_linear + lens_light.n_linear`` amplitudes in that order:

- the source columns are ``blur(basis(ray_shoot(lens_k, x, y)))`` as before;
- the lens-light columns are ``blur(lens_light.basis(x, y))``: the same sub-pixel centres
  ``(x, y)`` of each cutout (sky coordinates, arcsec, the frame's origin at the lens centre),
  *not* ray-shot, through the same PSF. For the CAB set-up one global lens-light model serves
  every cutout: each cutout evaluates it in its own sky coordinates.

Column order of the design matrix: source basis, lens-light basis, point sources.
"""

# jaxtyping shape strings are not Python expressions (jaxtyping FAQ: ignore F722).
# ruff: noqa: F722

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxcab.light.base import LightProfile, _check_amplitudes


class SourceAndLensLight(eqx.Module):
    """Lensed ``source`` light (a :class:`~jaxcab.light.base.LightProfile`, or None: lens
    light and point sources only) plus unlensed ``lens_light`` (a light profile, e.g.
    ``Sersic(...) + Sersic(...)``). Amplitudes: the source's, then the lens light's."""

    source: LightProfile | None
    lens_light: LightProfile

    def __check_init__(self):
        if self.source is not None and not isinstance(self.source, LightProfile):
            raise ValueError(
                f"SourceAndLensLight.source must be a LightProfile or None, got "
                f"{type(self.source).__name__}"
            )
        if not isinstance(self.lens_light, LightProfile):
            raise ValueError(
                f"SourceAndLensLight.lens_light must be a LightProfile, got "
                f"{type(self.lens_light).__name__}"
            )

    @property
    def n_source(self) -> int:
        """Number of source amplitudes (static)."""
        return 0 if self.source is None else self.source.n_linear

    @property
    def n_linear(self) -> int:
        """Number of linear amplitudes, source then lens light (static)."""
        return self.n_source + self.lens_light.n_linear

    @property
    def amplitudes(self) -> Float[Array, " n_linear"]:
        parts = [jnp.atleast_1d(self.lens_light.amplitudes)]
        if self.source is not None:
            parts.insert(0, jnp.atleast_1d(self.source.amplitudes))
        return jnp.concatenate(parts)

    def with_amplitudes(self, coeffs: Float[ArrayLike, " n_linear"]) -> SourceAndLensLight:
        """A copy with the source's and the lens light's amplitudes set from ``coeffs``."""
        coeffs = _check_amplitudes("SourceAndLensLight", self.n_linear, coeffs)
        n = self.n_source
        src = None if self.source is None else self.source.with_amplitudes(coeffs[:n])
        return SourceAndLensLight(src, self.lens_light.with_amplitudes(coeffs[n:]))


def split_light(
    source_light: LightProfile | SourceAndLensLight | None,
) -> tuple[LightProfile | None, LightProfile | None]:
    """``(lensed source, unlensed lens light)`` of a likelihood ``source_light`` argument."""
    if isinstance(source_light, SourceAndLensLight):
        return source_light.source, source_light.lens_light
    if source_light is not None and not isinstance(source_light, LightProfile):
        raise ValueError(
            "source_light must be a LightProfile, a SourceAndLensLight or None, got "
            f"{type(source_light).__name__}"
        )
    return source_light, None
