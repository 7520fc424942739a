"""Checks of a CAB prediction: refits under variants of the analysis (cutout size, source
order: :func:`cab_robustness_check`, :func:`cab_cutout_check`) and the source's shapelet order
by BIC (:func:`source_order_bic`), a profile centre locked onto a likelihood sample
(:func:`sample_distances`)."""

from jaxcab.fit.checks.cutout_check import CutoutCheck, cab_cutout_check
from jaxcab.fit.checks.lock_on import SampleDistances, sample_distances
from jaxcab.fit.checks.robustness import RobustnessCheck, cab_robustness_check, robust_covariance
from jaxcab.fit.checks.source_order import SourceOrderBIC, source_order_bic

__all__ = ["CutoutCheck", "RobustnessCheck", "SampleDistances", "SourceOrderBIC",
           "cab_cutout_check", "cab_robustness_check", "robust_covariance", "sample_distances",
           "source_order_bic"]
