"""Rendering with matplotlib: the live/off-screen ``Viewer``, rollout recording, publication
plots and animation export.

Importing this package does not import matplotlib; the modules that draw import it when they
first draw. Submodules:

* ``viewer``    — ``Viewer`` used by ``env.render()`` and the ``render`` command
* ``mixin``     — ``ViewerMixin``: the adapters' one viewer (opened on the first frame, closed, not copied)
* ``recording`` — ``Recorder``, ``Rollout``, ``record_rollout`` (numpy only)
* ``plots``     — y_e(t), θ_e(t), ψ⁻(t), v(t)/ω(t), regions(t), trajectory snapshots
* ``animation`` — ``save_animation`` (GIF via Pillow, MP4 via ffmpeg)
* ``style``     — robot/region colours and wedge geometry shared by all of the above
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Viewer": "viewer",
    "display_available": "viewer",
    "Recorder": "recording",
    "Rollout": "recording",
    "record_rollout": "recording",
    "save_animation": "animation",
    "robot_colors": "style",
    "REGION_LABELS": "style",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    # Lazy (PEP 562): `from enclosing_env.render import Viewer` works without paying for
    # matplotlib until a figure is actually made.
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
