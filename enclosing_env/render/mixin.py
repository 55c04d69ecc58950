"""``ViewerMixin``: the one viewer of the adapters (``env``, ``vector``, ``gym_vector``).

The viewer is opened on the first frame (so that ``render_mode=None`` never imports matplotlib),
closed by ``_close_viewer`` and dropped from copies: a figure does not pickle, a copy opens its own.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from ..core.config import EnclosingConfig
    from ..core.sensing import Measurements
    from ..core.sim import BatchSim


class ViewerMixin:
    """Draws environment ``b`` of a ``BatchSim`` with the project's ``Viewer``; needs ``self.config``."""

    config: EnclosingConfig
    _viewer: Any = None

    def _draw_world(self, sim: BatchSim, b: int, mode: str, measurements: Measurements | None = None
                    ) -> np.ndarray | None:
        """One frame of environment ``b``: an RGB array in "rgb_array" mode, None in "human"."""
        if self._viewer is None:
            from .viewer import Viewer  # lazy: render_mode=None never imports matplotlib

            self._viewer = Viewer(self.config, mode=mode)
        from .recording import world_sample

        return self._viewer.draw(sim.state[b], measurements, sim.time, **world_sample(sim, self.config, b))

    def _close_viewer(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None

    def __getstate__(self) -> dict[str, Any]:
        st = self.__dict__.copy()
        st["_viewer"] = None  # a figure does not survive a copy (its canvas is lost): a copy draws its own
        return st
