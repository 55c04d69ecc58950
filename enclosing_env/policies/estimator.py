"""Deprecated: the estimator moved to ``enclosing_env.policies.onboard`` (``onboard.estimator``,
its filters ``onboard.target_filter`` and ``onboard.gap_filter``). Kept one release."""

import warnings

from .onboard import Estimator, EstimatorParams

warnings.warn("enclosing_env.policies.estimator is deprecated: import Estimator and EstimatorParams from "
              "enclosing_env.policies.onboard", DeprecationWarning, stacklevel=2)

__all__ = ["Estimator", "EstimatorParams"]
