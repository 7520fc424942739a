"""The paper's mock suites: the 27-mock suite of §3-4 and the high-SNR suites of Appendix C."""

from __future__ import annotations

import dataclasses
from typing import Any

from jaxcab.mocks.make import make_mock
from jaxcab.mocks.mock import Mock

SUITES = ("paper27", "high_snr")
PAPER27_CASES = ("baseline", "multipoles", "subhalo")
PAPER27_CONFIGURATIONS = ("cross", "cusp", "fold")
PAPER27_P_MIN = (400.0, 700.0, 900.0)
HIGH_SNR_P_MIN = 5e5
#: SNR_arc range of the paper's 27 mocks (§3.1.3: 70 < SNR_arc < 200)
PAPER27_SNR_ARC = (70.0, 200.0)


@dataclasses.dataclass(frozen=True)
class MockSpec:
    """Everything :func:`~jaxcab.mocks.make.make_mock` needs to rebuild one mock."""

    case: str
    configuration: str | None
    p_min: float
    seed: int
    source: str = "real"
    overrides: tuple[tuple[str, Any], ...] = ()

    @property
    def name(self) -> str:
        conf = self.configuration or "any"
        return f"{self.case}-{conf}-pmin{self.p_min:g}-seed{self.seed}"

    def build(self) -> Mock:
        return make_mock(self.case, self.configuration, self.p_min, self.seed,
                         source=self.source, **dict(self.overrides))


def suite_specs(name: str, seed: int = 0, n: int | None = None, *, case: str = "baseline",
                **overrides) -> list[MockSpec]:
    """The specs of a suite. ``"paper27"``: 3 cases x cross/cusp/fold x P_min in {400, 700,
    900} (``n`` must be None or 27); ``"high_snr"``: ``n`` (default 100) mocks of ``case`` with an
    elliptical Sérsic host from the COSMOS fits and P_min = 5e5 (Appendix C; use
    ``case="multipoles_physical"`` for the a4 ~ N(0, 0.01) rows). Mock ``k`` has seed
    ``1000 seed + k``; ``overrides`` go to every mock (e.g. ``cutout_size=50``). The paper27
    mocks are drawn with ``snr_arc_range=PAPER27_SNR_ARC`` (70-200, the paper's range;
    without it about a quarter of the draws land above 200: systems whose faintest image is
    barely magnified need a bright host to reach P_min there); pass ``snr_arc_range=None``
    to turn it off."""
    if name == "paper27":
        overrides.setdefault("snr_arc_range", PAPER27_SNR_ARC)
        if overrides["snr_arc_range"] is None:
            del overrides["snr_arc_range"]
        else:
            overrides["snr_arc_range"] = tuple(float(v) for v in overrides["snr_arc_range"])
    ov = tuple(sorted(overrides.items()))
    if name == "paper27":
        if n not in (None, 27):
            raise ValueError(f"the paper27 suite has 27 mocks, got n={n}")
        specs = []
        for c in PAPER27_CASES:
            for conf in PAPER27_CONFIGURATIONS:
                for p in PAPER27_P_MIN:
                    specs.append(MockSpec(c, conf, p, 1000 * seed + len(specs), "real", ov))
        return specs
    if name == "high_snr":
        n = 100 if n is None else n
        if not (isinstance(n, int) and n >= 1):
            raise ValueError(f"n must be an integer >= 1, got {n!r}")
        return [MockSpec(case, None, HIGH_SNR_P_MIN, 1000 * seed + k, "sersic", ov)
                for k in range(n)]
    raise ValueError(f"suite must be one of {SUITES}, got {name!r}")


def make_suite(name: str, seed: int = 0, n: int | None = None, *, progress: bool = True,
               **kwargs) -> list[Mock]:
    """Build every mock of :func:`suite_specs` (with a progress bar)."""
    specs = suite_specs(name, seed, n, **kwargs)
    if progress:
        from tqdm.auto import tqdm

        specs = tqdm(specs, desc=f"mocks ({name})", unit="mock")
    return [s.build() for s in specs]
