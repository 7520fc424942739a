"""Campaign specs: a TOML file -> a list of :class:`Task` with deterministic ids.

A spec holds a name, campaign-wide ``[mock]`` (overrides of
:func:`~jaxcab.mocks.make_mock`) and ``[fit]`` defaults, and one or more ``[[group]]``
tables, each a mock suite (:func:`~jaxcab.mocks.suite_specs`) with its own ``mock`` / ``fit``
overrides (a row of Table sys_uncert, say)::

    name = "high_snr"

    [mock]                 # every mock
    supersampling = 1

    [fit]                  # every task
    methods = ["cab"]
    n_realizations = 4

    [[group]]
    label = "2.0-80-50-baseline"
    suite = "high_snr"     # or "paper27" (then ``cases = [...]`` may pick some of its cases)
    n = 100
    seed = 0
    case = "baseline"
    p_min = 5e4            # optional (high_snr): instead of the suite's 5e5
    [group.mock]
    cutout_size = 40

A task id is ``<label>-<mock name>-<hash>``, the hash over the mock spec and the fit options:
the same spec always gives the same ids, and changing a fit option gives new tasks (the old
results stay in the store, the report only reads the current ones).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any

from jaxcab.fit.sample import NUTSOptions
from jaxcab.mocks.make import CASES, check_mock_options
from jaxcab.mocks.suites import PAPER27_CASES, SUITES, MockSpec, suite_specs
from jaxcab.stats import DEFAULT_PCC, DEFAULT_SIGMA_S
from jaxcab.vocabulary import (
    CAB_DEFLECTORS,
    CAB_IMAGES,
    CAB_RESAMPLE,
    LEAST_SQUARES_SOLVERS,
    MACRO_INITS,
    METHODS,
    OLD_METHODS,
    SOLVERS,
    method_name,
)
from jaxcab.vocabulary import MACRO_METHODS as MODELS

FIT_DEFAULTS: dict[str, Any] = dict(
    methods=list(METHODS),
    n_realizations=30,      # CAB noise realisations (vmapped in one call)
    max_steps=500,          # BFGS steps, macromodel and CAB
    macro_starts=8,
    cab_starts=1,
    macro_init="truth",     # "truth" (true lens, multipoles dropped for EPL+shear) | "generic"
    cab_init="truth",       # "truth" or one of MODELS (init from that macro fit)
    sample=False,           # NUTS for the sigmas (paper); "laplace": CAB with Fisher for
                            # Sigma_MCMC; False: Fisher (macro) / realisation scatter (CAB)
    sample_options={},
    sigma_s=DEFAULT_SIGMA_S,  # CAB systematic budget (jaxcab.stats: our own calibration)
    pcc=DEFAULT_PCC,        # c² / sigma_s²
    max_retries=1,          # reruns of a task whose worker process died
    cab_exclude="none",     # CAB pixels left out: "none" (the paper's) | "far_side" (of the
                            # critical curves of the CAB's starting lens; jaxcab.fit.far_side)
    cab_n_max=5,            # the CAB source's shapelet order (the paper's 5)
    cab_cutout_size=0,      # the CAB's default cutout side in pixels (0: the mock's cutouts;
                            # else remade around the true images, jaxcab.fit.with_cutout_size)
    cab_deflector="sie",    # "sie" (SIE + MST) | "sis" (SIS + MST, dtan lambda_tan = 0) | "tan3"
    certify=False,          # certify each CAB fit (gradient, Hessian: jaxcab.fit.certify)
    solver="bfgs",          # "bfgs" | "levenberg_marquardt" | "dogleg" (jaxcab.fit.optimise)
    polish="none",          # "none" | a least-squares method run where the solver stopped
                            # with a large gradient (BFGSOptions.polish)
    cab_images="noisy",     # "noisy" (noise realisations) | "noiseless" (the mock's model,
                            # the data's variance: the bias alone, for calibrations) |
                            # "residuals" (resampled residuals of the CAB's start fit, a user's)
    cab_sersic_core=0.0,    # the CAB's Sérsic soft core: arcsec >= 0 | "auto" (a quarter of a
                            # sample: jaxcab.fit.setups.sample_core)
    macro_screen=0,         # the macromodel's start screen: BFGS steps before only the best
                            # starts go on (BFGSOptions.screen_steps); 0: every start to the end
    blind=False,            # fit an Observation of the mock without its truth (a user's view:
                            # any use of the truth raises); the truth enters the record only
    cab_resample="macro",   # with cab_images = "residuals": whose residuals (fit_cab's
                            # resample): "macro" (the start fit's) | "cab" (the CAB's own fit)
)
"""Fit options of a task (``[fit]`` / ``[group.fit]``)."""

#: options added after campaigns were run: left out of the task-id hash at their defaults, so
#: the ids (and stored results) of the specs that predate them stay the same
_LATE_KEYS = ("cab_exclude", "cab_n_max", "cab_cutout_size", "cab_deflector", "certify",
              "solver", "cab_images", "polish", "cab_sersic_core", "macro_screen", "blind",
              "cab_resample")

_GROUP_KEYS = {"label", "suite", "n", "seed", "case", "cases", "mock", "fit", "p_min"}
_TOP_KEYS = {"name", "description", "mock", "fit", "group"}
_LABEL = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")  # no leading '.', so never '.' or '..'


def check_task_id(task_id) -> str:
    """``task_id`` if it is a safe file name (letters, digits, '_.+-', not starting with '.',
    at most 200 characters); else ``ValueError``. Ids name files in a store, so a crafted
    ``tasks.json`` must not reach outside it."""
    if not (isinstance(task_id, str) and len(task_id) <= 200 and _LABEL.match(task_id)):
        raise ValueError(f"bad task id {task_id!r}: letters, digits and '_.+-' only, not "
                         f"starting with '.', at most 200 characters")
    return task_id


@dataclasses.dataclass(frozen=True)
class Task:
    """One (mock, fits) unit of work. ``mock``: the :class:`~jaxcab.mocks.MockSpec`;
    ``fit``: the options of :data:`FIT_DEFAULTS`; ``group``: its group label."""

    id: str
    group: str
    mock: MockSpec
    fit: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        m = self.mock
        return {"id": self.id, "group": self.group, "fit": self.fit,
                "mock": {"case": m.case, "configuration": m.configuration, "p_min": m.p_min,
                         "seed": m.seed, "source": m.source,
                         "overrides": [list(kv) for kv in m.overrides]}}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Task:
        m = d["mock"]
        spec = MockSpec(m["case"], m["configuration"], float(m["p_min"]), int(m["seed"]),
                        m["source"], tuple((k, v) for k, v in m["overrides"]))
        return cls(check_task_id(d["id"]), d["group"], spec, dict(d["fit"]))


@dataclasses.dataclass(frozen=True)
class CampaignSpec:
    """A parsed spec: ``name``, ``tasks`` (in spec order) and the raw ``source`` text."""

    name: str
    tasks: tuple[Task, ...]
    source: str
    description: str = ""

    @property
    def groups(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(t.group for t in self.tasks))


def _check_keys(table: dict, allowed: set, where: str) -> None:
    bad = sorted(set(table) - allowed)
    if bad:
        raise ValueError(f"{where}: unknown key(s) {bad}; allowed: {sorted(allowed)}")


def _non_negative(v) -> bool:
    """``v`` is a finite number >= 0 (not a bool)."""
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v >= 0


def _check_fit(fit: dict, where: str) -> dict:
    _check_keys(fit, set(FIT_DEFAULTS), f"{where} [fit]")
    out = {**FIT_DEFAULTS, **fit}
    methods = out["methods"]
    if isinstance(methods, list):  # the old spellings, mapped with a warning
        methods = [method_name(m, METHODS, what=f"{where}: fit.methods entry")
                   if isinstance(m, str) and m in OLD_METHODS else m for m in methods]
    if isinstance(out["cab_init"], str) and out["cab_init"] in OLD_METHODS:
        out["cab_init"] = method_name(out["cab_init"], MODELS, what=f"{where}: fit.cab_init")
    if (not isinstance(methods, list) or not methods
            or any(m not in METHODS for m in methods) or len(set(methods)) != len(methods)):
        raise ValueError(f"{where}: fit.methods must be a non-empty list of distinct names "
                         f"from {METHODS}, got {methods!r}")
    out["methods"] = [m for m in METHODS if m in methods]
    for key in ("n_realizations", "max_steps", "macro_starts", "cab_starts"):
        v = out[key]
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
            raise ValueError(f"{where}: fit.{key} must be an integer >= 1, got {v!r}")
    if not (isinstance(out["max_retries"], int) and out["max_retries"] >= 0):
        raise ValueError(f"{where}: fit.max_retries must be an integer >= 0, "
                         f"got {out['max_retries']!r}")
    if out["cab_init"] not in ("truth", *MODELS):
        raise ValueError(f"{where}: fit.cab_init must be 'truth' or one of {MODELS}, "
                         f"got {out['cab_init']!r}")
    if "cab" in out["methods"] and out["cab_init"] in MODELS \
            and out["cab_init"] not in out["methods"]:
        raise ValueError(f"{where}: fit.cab_init = {out['cab_init']!r} needs that macromodel "
                         f"in fit.methods")
    if out["macro_init"] not in MACRO_INITS:
        raise ValueError(f"{where}: fit.macro_init must be 'truth' or 'generic', "
                         f"got {out['macro_init']!r}")
    if not (isinstance(out["sample"], bool) or out["sample"] == "laplace"):
        raise ValueError(f"{where}: fit.sample must be true, false or \"laplace\", got "
                         f"{out['sample']!r}")
    if not isinstance(out["sample_options"], dict):
        raise ValueError(f"{where}: fit.sample_options must be a table")
    try:
        NUTSOptions.of(out["sample_options"])
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: fit.sample_options: {err}") from err
    if out["cab_exclude"] not in ("none", "far_side"):
        raise ValueError(f"{where}: fit.cab_exclude must be \"none\" or \"far_side\", got "
                         f"{out['cab_exclude']!r}")
    for key, lo in (("cab_n_max", 0), ("cab_cutout_size", 0), ("macro_screen", 0)):
        v = out[key]
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= lo):
            raise ValueError(f"{where}: fit.{key} must be an integer >= {lo}, got {v!r}")
    if 0 < out["cab_cutout_size"] < 10:
        raise ValueError(f"{where}: fit.cab_cutout_size must be 0 (the mock's) or >= 10 "
                         f"pixels, got {out['cab_cutout_size']}")
    for key, allowed in (("cab_deflector", CAB_DEFLECTORS), ("solver", SOLVERS),
                         ("polish", ("none", *LEAST_SQUARES_SOLVERS)),
                         ("cab_images", CAB_IMAGES), ("cab_resample", CAB_RESAMPLE)):
        if out[key] not in allowed:
            raise ValueError(f"{where}: fit.{key} must be one of {allowed}, got {out[key]!r}")
    for key in ("certify", "blind"):
        if not isinstance(out[key], bool):
            raise ValueError(f"{where}: fit.{key} must be true or false, got {out[key]!r}")
    _check_truth_free(out, where)
    core = out["cab_sersic_core"]
    if not (core == "auto" or _non_negative(core)):
        raise ValueError(f"{where}: fit.cab_sersic_core must be a number >= 0 (arcsec) or "
                         f"\"auto\", got {core!r}")
    for key in ("sigma_s", "pcc"):
        v = out[key]
        if not (_non_negative(v) and (key == "sigma_s" or v <= 1)):
            raise ValueError(f"{where}: fit.{key} must be a finite number >= 0 (pcc <= 1), "
                             f"got {v!r}")
    return out


def _check_truth_free(fit: dict, where: str) -> None:
    """``cab_images = "residuals"`` needs a macromodel start; ``blind = true`` every option
    that reads the truth off (``ValueError`` naming the first that does)."""
    cab = "cab" in fit["methods"]
    if cab and fit["cab_images"] == "residuals" and fit["cab_init"] == "truth":
        raise ValueError(f"{where}: fit.cab_images = \"residuals\" resamples the residuals of "
                         f"the CAB's start fit: set fit.cab_init to one of {MODELS}")
    if not fit["blind"]:
        return
    reads_truth = [
        ("macro_init", fit["macro_init"] == "truth" and any(m in MODELS for m in fit["methods"]),
         '"generic"'),
        ("cab_init", cab and fit["cab_init"] == "truth", f"one of {MODELS}"),
        ("cab_images", cab and fit["cab_images"] != "residuals", '"residuals"'),
        ("cab_cutout_size", cab and fit["cab_cutout_size"] != 0, "0"),
    ]
    for key, bad, allowed in reads_truth:
        if bad:
            raise ValueError(f"{where}: fit.blind = true fits without the truth, but fit.{key} "
                             f"= {fit[key]!r} reads it: set it to {allowed}")


#: make_mock keywords that are not DEFAULTS / lens-prior overrides
_MOCK_KWARGS = ("psf", "lens_light", "snr_arc_range", "max_draws")


def _check_mock(mock: dict, where: str) -> dict:
    if not isinstance(mock, dict):
        raise ValueError(f"{where}: mock must be a table")
    return dict(mock)


def _check_mock_keys(mock: dict, cases, where: str) -> None:
    """The [mock] options checked now (names and values), not later inside the workers."""
    opts = {k: v for k, v in mock.items() if k not in _MOCK_KWARGS}
    for case in cases:
        try:
            check_mock_options(case, opts, max_draws=mock.get("max_draws", 50))
        except (TypeError, ValueError) as err:
            raise ValueError(f"{where} [mock]: {err}") from err


def _int_option(g: dict, key: str, default, where: str, lo: int):
    v = g.get(key, default)
    if v is None and default is None:
        return None
    if not (isinstance(v, int) and not isinstance(v, bool) and v >= lo):
        raise ValueError(f"{where}: {key} must be an integer >= {lo}, got {v!r}")
    return v


def _task_id(label: str, spec: MockSpec, fit: dict) -> str:
    fit = {k: v for k, v in fit.items() if not (k in _LATE_KEYS and v == FIT_DEFAULTS[k])}
    payload = json.dumps({"mock": dataclasses.asdict(spec), "fit": fit}, sort_keys=True,
                         default=str)
    digest = hashlib.sha256(payload.encode()).hexdigest()[:10]
    return f"{label}-{spec.name}-{digest}"


def parse_spec(text: str) -> CampaignSpec:
    """Parse the TOML text of a spec (see the module docstring); ``ValueError`` on bad input."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"the spec is not valid TOML: {err}") from err
    _check_keys(raw, _TOP_KEYS, "spec")
    name = raw.get("name")
    if not (isinstance(name, str) and _LABEL.match(name)):
        raise ValueError(f"spec: name must be a string of letters, digits, '_.+-' starting "
                         f"with a letter or digit, got {name!r}")
    top_mock = _check_mock(raw.get("mock", {}), "spec")
    top_fit = raw.get("fit", {})
    groups = raw.get("group")
    if not isinstance(groups, list) or not groups:
        raise ValueError("spec: needs at least one [[group]] table")
    tasks: list[Task] = []
    labels: set[str] = set()
    for k, g in enumerate(groups):
        where = f"group {k}"
        _check_keys(g, _GROUP_KEYS, where)
        label = g.get("label", f"g{k}")
        if not (isinstance(label, str) and _LABEL.match(label)) or label in labels:
            raise ValueError(f"{where}: label must be a unique string of letters, digits, "
                             f"'_.+-', got {label!r}")
        labels.add(label)
        suite = g.get("suite", "high_snr")
        if suite not in SUITES:
            raise ValueError(f"{where}: suite must be one of {SUITES}, got {suite!r}")
        case = g.get("case", "baseline")
        if suite == "high_snr" and case not in CASES:
            raise ValueError(f"{where}: case must be one of {CASES}, got {case!r}")
        mock = {**top_mock, **_check_mock(g.get("mock", {}), where)}
        # keys beyond DEFAULTS are lens-prior overrides (Table tab:mock_params): make_mock checks
        source = mock.pop("source", None)
        fit = _check_fit({**top_fit, **g.get("fit", {})}, where)
        kw = {"case": case} if suite == "high_snr" else {}
        seed = _int_option(g, "seed", 0, where, 0)
        n = _int_option(g, "n", None, where, 1)
        cases = g.get("cases")
        if suite == "high_snr":
            _check_mock_keys(mock, [case], where)
        else:
            _check_mock_keys(mock, cases if isinstance(cases, list) else PAPER27_CASES, where)
        specs = suite_specs(suite, seed, n, **kw, **mock)
        if cases is not None:
            if suite != "paper27" or not isinstance(cases, list) or not cases \
                    or any(c not in PAPER27_CASES for c in cases):
                raise ValueError(f"{where}: cases (paper27 suite only) must be a non-empty "
                                 f"list from {PAPER27_CASES}, got {cases!r}")
            specs = [s for s in specs if s.case in cases]
        p_min = g.get("p_min")
        if p_min is not None:
            if suite != "high_snr" or not isinstance(p_min, int | float) or not p_min > 0:
                raise ValueError(f"{where}: p_min (high_snr suite only) must be a number > 0, "
                                 f"got {p_min!r}")
            specs = [dataclasses.replace(s, p_min=float(p_min)) for s in specs]
        if source is not None:
            if source not in ("real", "sersic"):
                raise ValueError(f"{where}: mock.source must be 'real' or 'sersic'")
            specs = [dataclasses.replace(s, source=source) for s in specs]
        tasks += [Task(_task_id(label, s, fit), label, s, fit) for s in specs]
    ids = [t.id for t in tasks]
    if len(set(ids)) != len(ids):
        raise ValueError("spec: two tasks have the same id (a group repeated?)")
    return CampaignSpec(name, tuple(tasks), text, str(raw.get("description", "")))


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and parse a TOML spec file."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no spec file at {path}")
    return parse_spec(path.read_text())
