"""Onboard components: what each robot computes from its own readings and commands.

``odometry`` (the dead reckoning), ``target_filter`` (the Kalman filter of the target),
``gap_filter`` (the filtered neighbour gaps), ``estimator`` (the ``Estimator`` composing them in
front of any controller) and ``safety_filter`` (the ``SafetyFilter``); their parameter records
are in ``params``.
"""

from .estimator import Estimator
from .gap_filter import GapFilter
from .odometry import Odometry
from .params import FILTER_DEFAULTS, EstimatorParams, SafetyFilterParams
from .safety_filter import MATCH, MEMBER_MARGIN, MEMORY_SLOTS, RETREAT_SPEEDS, SPEED_SCALES, SafetyFilter, filter_config
from .target_filter import TargetFilter

__all__ = ["FILTER_DEFAULTS", "MATCH", "MEMBER_MARGIN", "MEMORY_SLOTS", "RETREAT_SPEEDS", "SPEED_SCALES", "Estimator",
           "EstimatorParams", "GapFilter", "Odometry", "SafetyFilter", "SafetyFilterParams", "TargetFilter",
           "filter_config"]
