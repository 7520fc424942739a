"""The :class:`Mock` container: data, instrument, cutouts and all truth; one-file storage.

A mock is saved as one ``.npz`` file (numpy arrays) holding a JSON metadata string (format
version, instrument, cutouts, truth parameters). Loading what was saved gives identical
arrays; a corrupt, truncated or foreign file, or one whose arrays have the wrong shapes or
non-finite values, raises ``ValueError``. Saving is atomic (:mod:`jaxcab._atomic`): a killed
save leaves the old file or the new one, never half of one.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxcab._atomic import atomic_path
from jaxcab._npz import read_npz_json
from jaxcab.imaging.cutouts import Cutout
from jaxcab.imaging.grid import PixelGrid
from jaxcab.imaging.noise import NoiseModel, add_noise
from jaxcab.imaging.pixel_psf import PixelPSF
from jaxcab.imaging.psf import GaussianPSF
from jaxcab.lensing import CurvedArcQuantities
from jaxcab.mocks.lens_sampling import MockLensParams
from jaxcab.mocks.sources import RealGalaxyParams, SersicSourceParams
from jaxcab.mocks.subhalo import SubhaloParams

FORMAT = "jaxcab-mock"
FORMAT_VERSION = 1

_TRUTH_ARRAYS = (
    "beta",
    "x_images",
    "y_images",
    "point_magnification",
    "magnification",
    "observed_magnification",
    "log_flux_ratios",
    "observed_log_flux_ratios",
    "point_source_amp",
    "p_tot",
)
_IMAGE_ARRAYS = ("data", "model", "arc_model", "point_source_model", "noise_map")
_TRUTH_SHAPES = {"beta": (2,), "log_flux_ratios": (6,), "observed_log_flux_ratios": (6,)}
"""Truth arrays not of shape (4,) (one value per image)."""


@dataclasses.dataclass(frozen=True, eq=False)
class Truth:
    """Everything true about a mock.

    - ``lens_params`` (smooth EPL + shear [+ multipoles]), ``subhalo`` (or None), ``source``
      (real-galaxy or Sérsic host parameters), ``quasar_flux`` (source-plane, counts/s);
    - ``beta`` (2,) source position; ``x_images``, ``y_images`` (4,) image positions (arcsec) of
      the smooth lens, in :func:`jaxcab.solve.solve_lens_equation` order;
    - ``point_magnification`` (4,) signed point-source mu of the smooth lens;
      ``magnification`` (4,) finite-source |mu| of the smooth lens and
      ``observed_magnification`` (4,) with the subhalo (equal without one);
    - ``log_flux_ratios`` (6,) F_ij without subhalo, ``observed_log_flux_ratios`` (6,) with it;
    - ``curved_arc`` the CAB quantities of the smooth lens at each image (arrays of 4);
    - ``point_source_amp`` (4,) the quasar image fluxes in the data (= quasar_flux x observed
      |mu|); ``configuration`` label; ``p_tot`` (4,) lensing information per cutout.
    """

    lens_params: MockLensParams
    subhalo: SubhaloParams | None
    source: RealGalaxyParams | SersicSourceParams
    quasar_flux: float
    beta: np.ndarray
    x_images: np.ndarray
    y_images: np.ndarray
    point_magnification: np.ndarray
    magnification: np.ndarray
    observed_magnification: np.ndarray
    log_flux_ratios: np.ndarray
    observed_log_flux_ratios: np.ndarray
    curved_arc: CurvedArcQuantities
    point_source_amp: np.ndarray
    configuration: str
    p_tot: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class Mock:
    """A simulated quad: one noisy image ``data`` (ny, nx) with its noiseless ``model``, the
    extended ``arc_model`` and ``point_source_model``, the ``noise_map`` (rms of the noiseless
    model), the instrument (``frame``, ``psf``, ``noise``, ``supersampling``), the ``cutouts``,
    the ``truth``, and its provenance (``case``, ``seed``, ``settings``). ``p_min`` and
    ``snr_arc`` are the data-quality metrics of Appendix A."""

    data: np.ndarray
    model: np.ndarray
    arc_model: np.ndarray
    point_source_model: np.ndarray
    noise_map: np.ndarray
    frame: PixelGrid
    psf: GaussianPSF | PixelPSF
    noise: NoiseModel
    supersampling: int
    cutouts: tuple[Cutout, ...]
    truth: Truth
    case: str
    seed: int
    p_min: float
    snr_arc: float
    settings: dict[str, Any]

    # -- the true model ---------------------------------------------------------------------
    @property
    def smooth_lens(self):
        """The true lens without subhalo (EPL + shear [+ multipoles])."""
        return self.truth.lens_params.lens()

    @property
    def lens(self):
        """The true lens object, subhalo included."""
        lens = self.smooth_lens
        if self.truth.subhalo is not None:
            lens = lens + self.truth.subhalo.lens()
        return lens

    @property
    def cutout_size(self) -> int:
        """The nominal cutout side (pixels) before shrinking; likelihood stacks are padded
        to it, so that mocks of one suite share compiled fits."""
        size = int(self.settings.get("cutout_size", 0))
        return max(size, *(max(c.ny, c.nx) for c in self.cutouts))

    @property
    def source_light(self):
        return self.truth.source.light()

    def noise_realizations(self, n: int, key=None) -> jax.Array:
        """``n`` new noisy images (n, ny, nx) of the noiseless model (the paper's resampled
        noise maps; key default: derived from the mock's seed)."""
        key = jax.random.PRNGKey(self.seed + 1_000_003) if key is None else key
        return add_noise(key, self.model, self.noise, n)

    # -- storage ----------------------------------------------------------------------------
    def _metadata(self) -> dict[str, Any]:
        t = self.truth
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "case": self.case,
            "seed": int(self.seed),
            "p_min": float(self.p_min),
            "snr_arc": float(self.snr_arc),
            "settings": self.settings,
            "frame": {"nx": self.frame.nx, "ny": self.frame.ny,
                      "pixel_scale": float(self.frame.pixel_scale),
                      "origin": [float(v) for v in self.frame.origin]},
            "psf": _psf_metadata(self.psf),
            "noise": {"sigma_bkg": float(self.noise.sigma_bkg), "t_exp": float(self.noise.t_exp)},
            "supersampling": int(self.supersampling),
            "cutouts": [[c.row0, c.col0, c.ny, c.nx] for c in self.cutouts],
            "truth": {
                "lens_params": t.lens_params.to_dict(),
                "subhalo": None if t.subhalo is None else t.subhalo.to_dict(),
                "source_kind": "real" if isinstance(t.source, RealGalaxyParams) else "sersic",
                "source": t.source.to_dict(),
                "quasar_flux": float(t.quasar_flux),
                "configuration": t.configuration,
            },
        }

    def save(self, path: str | Path) -> Path:
        """Write the mock to one ``.npz`` file (arrays + JSON metadata); returns the path."""
        path = Path(path)
        arrays = {k: np.asarray(getattr(self, k)) for k in _IMAGE_ARRAYS}
        arrays.update({f"truth.{k}": np.asarray(getattr(self.truth, k)) for k in _TRUTH_ARRAYS})
        for name, value in self.truth.curved_arc._asdict().items():
            arrays[f"truth.curved_arc.{name}"] = np.asarray(value)
        if isinstance(self.psf, PixelPSF):
            arrays["psf.kernel"] = np.asarray(self.psf.kernel)
        arrays["metadata"] = np.array(json.dumps(self._metadata()))
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "xb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Mock:
        """Read a mock written by :meth:`save`; ``ValueError`` for a corrupt or foreign file."""
        arrays, meta = read_npz_json(path, "mock", FORMAT, FORMAT_VERSION)
        try:
            mock = cls._from_parts(arrays, meta)
        except (KeyError, TypeError) as err:
            raise ValueError(f"{path} is missing mock content ({err})") from err
        _check_loaded(mock, path)
        return mock

    @classmethod
    def _from_parts(cls, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Mock:
        tm = meta["truth"]
        source_cls = RealGalaxyParams if tm["source_kind"] == "real" else SersicSourceParams
        cab = CurvedArcQuantities(
            **{n: arrays[f"truth.curved_arc.{n}"] for n in CurvedArcQuantities._fields}
        )
        truth = Truth(
            lens_params=MockLensParams.from_dict(tm["lens_params"]),
            subhalo=None if tm["subhalo"] is None else SubhaloParams.from_dict(tm["subhalo"]),
            source=source_cls.from_dict(tm["source"]),
            quasar_flux=float(tm["quasar_flux"]),
            curved_arc=cab,
            configuration=tm["configuration"],
            **{k: arrays[f"truth.{k}"] for k in _TRUTH_ARRAYS},
        )
        fr = meta["frame"]
        return cls(
            **{k: arrays[k] for k in _IMAGE_ARRAYS},
            frame=PixelGrid(fr["nx"], fr["ny"], fr["pixel_scale"], origin=tuple(fr["origin"])),
            psf=_psf_from_metadata(meta["psf"], arrays),
            noise=NoiseModel(**meta["noise"]),
            supersampling=int(meta["supersampling"]),
            cutouts=tuple(Cutout(*c) for c in meta["cutouts"]),
            truth=truth,
            case=meta["case"],
            seed=int(meta["seed"]),
            p_min=float(meta["p_min"]),
            snr_arc=float(meta["snr_arc"]),
            settings=meta["settings"],
        )


def _check_loaded(mock: Mock, path) -> None:
    """``ValueError`` unless the images are (ny, nx) of the frame and finite, and the truth
    arrays have one value per image (4) or their own shape (:data:`_TRUTH_SHAPES`)."""
    shape = (mock.frame.ny, mock.frame.nx)
    for k in _IMAGE_ARRAYS:
        a = np.asarray(getattr(mock, k))
        if a.shape != shape:
            raise ValueError(f"{path}: mock {k} has shape {a.shape}, the frame needs {shape}")
        if not np.all(np.isfinite(a)):
            bad = int(np.sum(~np.isfinite(a)))
            raise ValueError(f"{path}: mock {k} has {bad} non-finite value(s) of {a.size}")
    arrays = {k: getattr(mock.truth, k) for k in _TRUTH_ARRAYS}
    arrays.update({f"curved_arc.{k}": v for k, v in mock.truth.curved_arc._asdict().items()})
    for k, v in arrays.items():
        want = _TRUTH_SHAPES.get(k, (4,))
        if np.shape(v) != want:
            raise ValueError(f"{path}: truth {k} has shape {np.shape(v)}, expected {want}")
    if len(mock.cutouts) != 4:
        raise ValueError(f"{path}: a mock has 4 cutouts, got {len(mock.cutouts)}")


def _psf_metadata(psf) -> dict[str, Any]:
    """JSON description of the PSF (a pixel kernel itself goes in the arrays as psf.kernel)."""
    if isinstance(psf, PixelPSF):
        return {"kind": "pixel", "supersampling_factor": int(psf.supersampling_factor)}
    return {"sigma": float(psf.sigma), "truncation": float(psf.truncation)}


def _psf_from_metadata(meta: dict[str, Any], arrays: dict[str, np.ndarray]):
    if meta.get("kind") == "pixel":
        return PixelPSF(arrays["psf.kernel"], int(meta["supersampling_factor"]))
    return GaussianPSF(**meta)
