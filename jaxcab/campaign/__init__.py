"""Campaigns: many (mock, fit) tasks on a Dask cluster, one results store, resumable, with
reports (paper Figs. summary_FR_prediction and slope_vs_pred_error, Table sys_uncert).

- ``spec``: TOML spec -> :class:`Task` list with deterministic ids (:func:`load_spec`);
- ``store``: one folder per campaign, one JSON file per finished or failed task (:class:`Store`);
- ``worker``: the task function (:func:`run_task`): mock, fits, plain numbers;
- ``runner``: :func:`run_campaign` on a ``LocalCluster`` or a given ``Client``;
- ``report``: :func:`write_report` (histograms, false-positive and systematics tables);
- ``cli``: ``jaxcab campaign run | status | report``.
"""

from jaxcab.campaign.runner import RunSummary, run_campaign
from jaxcab.campaign.spec import FIT_DEFAULTS, METHODS, CampaignSpec, Task, load_spec, parse_spec
from jaxcab.campaign.store import Store
from jaxcab.campaign.worker import run_task

__all__ = ["FIT_DEFAULTS", "METHODS", "CampaignSpec", "RunSummary", "Store", "Task",
           "load_spec", "parse_spec", "run_campaign", "run_task"]
