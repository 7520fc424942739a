"""Do other screens recover the optima the default screen misses? The macromodel fit of the
mocks where it missed (``quick.jsonl``) with ``screen_steps`` 40 / 80, ``keep`` 3 / 4 and 16
starts; -log L above the lowest of ``quick.jsonl`` and these. Run from the project root:

    python examples/results/macro_screen/variants.py > examples/results/macro_screen/variants.txt
"""

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, "benchmarks")
from bench_macro_global import SIGMA_ASTRO, neg_log_l  # noqa: E402

from jaxcab.fit import fit_macromodel  # noqa: E402
from jaxcab.fit._inputs import fit_inputs  # noqa: E402
from jaxcab.likelihood.positions import ImagePositions  # noqa: E402
from jaxcab.mocks import make_mock  # noqa: E402
from jaxcab.observation import Observation  # noqa: E402

HERE = Path(__file__).parent
ROWS = {(r["config"], r["seed"]): r
        for r in map(json.loads, (HERE / "quick.jsonl").read_text().splitlines())}
VARIANTS = {"screen": dict(screen_steps=40, keep=3), "keep4": dict(screen_steps=40, keep=4),
            "s80": dict(screen_steps=80, keep=3),
            "n16": dict(screen_steps=40, keep=3, n_starts=16)}
MOCKS = [("cross", 3), ("cusp", 5), ("cross", 7), ("cusp", 7), ("fold", 2), ("cross", 1)]

for cfg, seed in MOCKS:
    mock = make_mock("baseline", cfg, 700.0, seed=seed, pixel_scale=0.05, n_pix=100,
                     theta_E=1.5, cutout_size=20, supersampling=2)
    obs = Observation.from_mock(mock, keep_truth=False)
    inp = fit_inputs(obs)
    out = {}
    for name, kw in VARIANTS.items():
        t0 = time.perf_counter()
        r = fit_macromodel(obs, "epl_shear", seed=seed, init="generic", **kw)
        out[name] = (neg_log_l(r.model, inp.problem, inp.data, ImagePositions(SIGMA_ASTRO),
                               r.params), time.perf_counter() - t0)
    best = min(out["screen"][0] - ROWS[(cfg, seed)]["screen"]["dloss"],
               *(v[0] for v in out.values()))
    print(cfg, seed, "all", round(ROWS[(cfg, seed)]["all"]["dloss"], 2),
          {k: (round(v[0] - best, 2), round(v[1])) for k, v in out.items()}, flush=True)
