"""Animation export: a recorded ``Rollout`` drawn frame by frame by the ``Viewer`` into a GIF
(matplotlib's Pillow writer) or an MP4 (matplotlib's ffmpeg writer, when ffmpeg is on PATH).

The viewer's figure and artists are reused for every frame; only their data change.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from .recording import Rollout
    from .viewer import Viewer

FORMATS = (".gif", ".mp4")


class FfmpegMissingError(RuntimeError):
    """MP4 asked for but no ffmpeg executable was found."""


def check_output_path(path: str | Path) -> Path:
    """Validate the suffix (and ffmpeg for .mp4) before anything is simulated."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"cannot write {str(p)!r}: the file name must end in .gif or .mp4")
    if suffix == ".mp4":
        from matplotlib.animation import FFMpegWriter

        if not FFMpegWriter.isAvailable():
            raise FfmpegMissingError(
                f"cannot write {str(p)!r}: MP4 needs ffmpeg, which is not on PATH. "
                "Write a .gif instead (needs nothing more), or install ffmpeg "
                "(e.g. `apt install ffmpeg`, `brew install ffmpeg`, `conda install ffmpeg`).")
    return p


def check_image_path(path: str | Path) -> Path:
    """Validate a still image's suffix (a format matplotlib writes; none: PNG) before anything
    is simulated."""
    from matplotlib.backend_bases import FigureCanvasBase

    p = Path(path)
    kinds = FigureCanvasBase.get_supported_filetypes()
    if p.suffix and p.suffix.lower()[1:] not in kinds:
        raise ValueError(f"cannot write {str(p)!r}: an image's name must end in one of "
                         f"{', '.join('.' + k for k in sorted(kinds))}")
    return p


def _gif_writer(fps: float, colors: int) -> Any:
    from matplotlib.animation import PillowWriter
    from PIL import Image

    class PaletteGifWriter(PillowWriter):
        """PillowWriter that reads the frame the viewer already rendered (no second render) and
        keeps it as an 8-bit palette image (¼ of RGBA's memory: a GIF holds every frame until
        it is written). Each frame gets its own adaptive palette, as Pillow would do anyway."""

        def grab_frame(self, **savefig_kwargs: Any) -> None:
            canvas = self.fig.canvas
            canvas.draw()
            rgb = np.asarray(canvas.buffer_rgba())[..., :3]
            im = Image.fromarray(np.ascontiguousarray(rgb), mode="RGB")
            self._frames.append(im.quantize(colors=colors, method=Image.Quantize.MEDIANCUT,
                                            dither=Image.Dither.NONE))

    return PaletteGifWriter(fps=fps)


def draw_sample(viewer: Viewer, rollout: Rollout, k: int) -> None:
    """Update ``viewer`` to sample k of ``rollout`` (ψ⁻ shown as "–" where undefined)."""
    psi = np.where(rollout.has_neighbour[k], rollout.psi_minus[k], np.nan)
    viewer.update(rollout.states[k], time=float(rollout.times[k]), psi_minus=psi,
                  regions=None if rollout.regions is None else rollout.regions[k],
                  **{name: getattr(rollout, name)[k] for name in ("target", "alive", "present", "measured")
                     if getattr(rollout, name) is not None})


def save_still(rollout: Rollout, path: str | Path, *, index: int = -1, trail_length: float | None = 5.0,
               show_regions: bool = True, show_psi: bool = False, size: tuple[int, int] = (480, 480)) -> Path:
    """Write sample ``index`` (default: the last) as an image (.png, .pdf, …), with the same
    trails as the animation's frame there (the samples before it are replayed)."""
    from .viewer import Viewer

    if rollout.config is None:
        raise ValueError("the rollout has no config (needed for R, r0 and the target)")
    k = range(len(rollout))[index]
    viewer = Viewer(rollout.config, mode="rgb_array", trail_length=trail_length, size=size,
                    show_regions=show_regions and rollout.regions is not None, show_psi=show_psi)
    viewer.fix_view(rollout.states)  # the animation's view
    try:
        for j in range(k + 1):
            draw_sample(viewer, rollout, j)
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        viewer.figure.savefig(p, dpi=viewer.figure.dpi)
    finally:
        viewer.close()
    return p


def save_animation(rollout: Rollout, path: str | Path, *, fps: float = 20.0, frames: np.ndarray | None = None,
                   trail_length: float | None = 5.0, show_regions: bool = True, show_psi: bool = False,
                   size: tuple[int, int] = (480, 480), gif_colors: int = 128, progress: bool = True) -> Path:
    """Write ``rollout`` as an animation, one frame per recorded sample (or per index in ``frames``).

    Args:
        rollout: from ``record_rollout`` (``every=k`` there sets the time between frames).
        path: ``*.gif`` or ``*.mp4`` (MP4 needs ffmpeg on PATH; ``FfmpegMissingError`` otherwise).
        fps: playback frames per second.
        frames: sample indices to draw (default: all).
        trail_length, show_regions, show_psi, size: passed to the ``Viewer``; regions are shown only
            if the rollout has them.
        gif_colors: palette size of each GIF frame (2–256); fewer colours, smaller file.
        progress: tqdm progress bar.

    Returns:
        the path written.
    """
    from .viewer import Viewer

    p = check_output_path(path)
    if not 2 <= int(gif_colors) <= 256:
        raise ValueError(f"gif_colors={gif_colors!r} is invalid: must be in [2, 256]")
    if not (fps > 0):
        raise ValueError(f"fps={fps!r} is invalid: must be > 0")
    cfg = rollout.config
    if cfg is None:
        raise ValueError("the rollout has no config (needed for R, r0 and the target)")
    idx = np.arange(len(rollout)) if frames is None else np.asarray(frames, dtype=np.int64)
    viewer = Viewer(cfg, mode="rgb_array", trail_length=trail_length, size=size,
                    show_regions=show_regions and rollout.regions is not None, show_psi=show_psi)
    viewer.fix_view(rollout.states[idx])  # one view for the whole animation: no zoom, no clipped robot
    if p.suffix.lower() == ".gif":
        writer = _gif_writer(fps, gif_colors)
    else:
        from matplotlib.animation import FFMpegWriter

        writer = FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    p.parent.mkdir(parents=True, exist_ok=True)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(idx), desc=f"writing {p.name}", unit="frame")
    try:
        with writer.saving(viewer.figure, str(p), dpi=viewer.figure.dpi):
            for k in idx:
                draw_sample(viewer, rollout, int(k))
                writer.grab_frame()
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        viewer.close()
    return p
