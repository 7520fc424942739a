"""Campaigns: many (mock, fit) tasks on a Dask cluster, one results store, resumable, with
reports (paper Figs. summary_FR_prediction and slope_vs_pred_error, Table sys_uncert).

- ``spec``: TOML spec -> :class:`Task` list with deterministic ids (:func:`load_spec`);
- ``store``: one folder per campaign, one JSON file per finished or failed task (:class:`Store`);
- ``worker``: the task function (:func:`run_task`): mock, fits, plain numbers;
- ``runner``: :func:`run_campaign` on a ``LocalCluster`` or a given ``Client``;
- ``report``: :func:`write_report` (histograms, false-positive and systematics tables);
- ``calibrate``: :func:`calibrate_systematics` (the CAB's own sigma_s, c on high-SNR mocks);
- ``cli``: ``jaxcab campaign run | status | report | robustness``, ``jaxcab calibrate``.
"""

from __future__ import annotations

# name -> module, imported when first used (dask and the fit stack load only then)
from jaxcab._runtime import lazy_exports

_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("RunSummary", "run_campaign"), "jaxcab.campaign.runner"),
    **dict.fromkeys(("FIT_DEFAULTS", "METHODS", "CampaignSpec", "Task", "load_spec",
                     "parse_spec"), "jaxcab.campaign.spec"),
    "Store": "jaxcab.campaign.store",
    "run_task": "jaxcab.campaign.worker",
    **dict.fromkeys(("Calibration", "calibrate_systematics", "calibration_from_results"),
                    "jaxcab.campaign.calibrate"),
}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
