"""Deprecated: the safety filter moved to ``enclosing_env.policies.onboard`` (``onboard.safety_filter``,
its parameters ``onboard.params.SafetyFilterParams``). Kept one release."""

import warnings

from .onboard import (
    FILTER_DEFAULTS,
    MATCH,
    MEMBER_MARGIN,
    MEMORY_SLOTS,
    RETREAT_SPEEDS,
    SPEED_SCALES,
    SafetyFilter,
    filter_config,
)

warnings.warn("enclosing_env.policies.safety_filter is deprecated: import SafetyFilter and filter_config from "
              "enclosing_env.policies.onboard", DeprecationWarning, stacklevel=2)

__all__ = ["FILTER_DEFAULTS", "MATCH", "MEMBER_MARGIN", "MEMORY_SLOTS", "RETREAT_SPEEDS", "SPEED_SCALES",
           "SafetyFilter", "filter_config"]
