"""Dead reckoning from the robot's own commands: the one odometry of the onboard components.

Each robot integrates, in a frame fixed at its pose when its episode started, the exact arc
(eq. (1)) of the command applied over each control period. It knows what the world applies from
its own configuration: the commands it issued, the actuation delay m (the command issued m
instants earlier applies; zero before the first arrives, as ``core.models.actuators`` does) and
the saturation ``bound`` (v̄, ω̄). Actuation noise makes the true pose wander off this estimate;
the components that use it account for that themselves.
"""

from __future__ import annotations

import numpy as np

from ...core.dynamics import unicycle_step


class Odometry:
    """Pose (M, 3) = (x, y, θ) of M robots, the command applied over the last period (M, 2) and the
    commands issued but not yet applied (M, delay, 2), oldest first.

    Args:
        delay: the actuation delay m (control steps).
        bound: the saturation (v̄, ω̄) the world applies to a command.
    """

    def __init__(self, delay: int, bound: np.ndarray) -> None:
        self.delay = delay
        self.bound = bound

    def start(self, M: int) -> None:
        """A fresh state for M robots, all at the origin of their frames."""
        self.pose = np.zeros((M, 3))
        self.applied = np.zeros((M, 2))
        self.queue = np.zeros((M, self.delay, 2))

    def reset(self, rows: np.ndarray) -> None:
        """Restart the robots of the boolean mask ``rows``."""
        self.pose[rows] = 0.0
        self.applied[rows] = 0.0
        self.queue[rows] = 0.0

    def advance(self, dt: float) -> None:
        """Move each pose by the arc of the command applied over the last period of length ``dt``."""
        self.pose = unicycle_step(self.pose, self.applied, dt)

    def issue(self, command: np.ndarray) -> None:
        """Queue the commands (M, 2); the oldest leaves the queue and is the one applied (saturated to
        ``bound``) over the coming period: ``command`` itself without delay."""
        stack = np.concatenate([self.queue, command[:, None]], axis=1)
        self.queue = stack[:, 1:]
        self.applied = np.clip(stack[:, 0], -self.bound, self.bound)
