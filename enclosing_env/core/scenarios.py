"""Initial-state generators (B, n, 3).

Each episode's start depends only on (config, root seed, episode index): episode k draws from
its own generator, ``SeedSequence(entropy=root, spawn_key=(k,))``. So a start never depends on
the batch size, on other episodes, or on the policy being evaluated.

* ``paper``    — Section 5's five states (n = 5).
* ``given``    — ``config.initial_state`` for every episode.
* ``in_range`` — positions uniform by area in the annulus r0 ≤ d ≤ 2R, headings uniform.
* ``square``   — positions uniform in an L×L square centred on the target, outside Z0,
                 headings uniform.
* ``mixed``    — each episode is ``in_range`` or ``square`` with probability 1/2 (for training
                 learners that must cope with both).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .config import EnclosingConfig


def episode_rng(root_entropy: int | Sequence[int], episode: int) -> np.random.Generator:
    """The generator of episode ``episode`` under a root seed."""
    ss = np.random.SeedSequence(entropy=root_entropy, spawn_key=(int(episode),))
    return np.random.Generator(np.random.PCG64(ss))


def _draw(config: EnclosingConfig, rng: np.random.Generator) -> np.ndarray:
    n = config.n_agents
    out = np.empty((n, 3))
    init = config.init
    if init == "mixed":
        init = "in_range" if rng.random() < 0.5 else "square"
    if init == "in_range":
        u = rng.random((n, 2))
        r0, rmax = config.r0, 2.0 * config.R
        d = np.sqrt(r0 * r0 + u[:, 0] * (rmax * rmax - r0 * r0))  # uniform by area
        phi = 2.0 * np.pi * u[:, 1] - np.pi
        out[:, 0] = config.target[0] + d * np.cos(phi)
        out[:, 1] = config.target[1] + d * np.sin(phi)
    else:  # square, with rejection of Z0
        half = 0.5 * config.square_size
        xy = rng.uniform(-half, half, (n, 2))
        bad = np.hypot(xy[:, 0], xy[:, 1]) < config.r0
        while bad.any():
            xy[bad] = rng.uniform(-half, half, (int(bad.sum()), 2))
            bad = np.hypot(xy[:, 0], xy[:, 1]) < config.r0
        out[:, :2] = xy + np.asarray(config.target)
    out[:, 2] = rng.uniform(-np.pi, np.pi, n)
    return out


def initial_states(config: EnclosingConfig, root_entropy: int | Sequence[int],
                   episodes: Sequence[int]) -> np.ndarray:
    """Start states (len(episodes), n, 3) for the given episode indices."""
    if config.init in ("paper", "given"):
        base = np.asarray(config.initial_state, dtype=np.float64)
        return np.repeat(base[None], len(episodes), axis=0)
    return np.stack([_draw(config, episode_rng(root_entropy, k)) for k in episodes])
