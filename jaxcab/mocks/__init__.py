"""The paper's mock quads: lens and source draws, subhalos, configurations, SNR and P_min,
the :class:`Mock` container, :func:`make_mock` and the suites."""

from jaxcab.mocks.make import CASES, make_mock
from jaxcab.mocks.mock import Mock, Truth
from jaxcab.mocks.suites import MockSpec, make_suite, suite_specs

__all__ = ["CASES", "Mock", "MockSpec", "Truth", "make_mock", "make_suite", "suite_specs"]
