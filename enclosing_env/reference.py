"""The reference tables of the task — observation, action, reward — written once, from the code.

The indices, bounds, field names, reward components and default weights come from the core
(``core.observation.layout``, ``core.reward.REWARD_COMPONENTS``, ``RewardWeights``); this module
adds only the words. The environment's docstring (``help(enclosing_env.parallel_env)``) and
``docs/observation.md`` are both rendered from it (a test keeps the file equal to
``enclosing-env info --markdown``), so the tables cannot drift from the code again.
"""

from __future__ import annotations

import dataclasses
import math

from .core.config import OBS_MODES, RewardWeights
from .core.observation import EXTRA_FIELDS, FINE_SCALE, NN_SCALE, layout
from .core.reward import FINE, PROX_FAR, PROX_SPAN, REWARD_COMPONENTS

_F, _N = f"{FINE_SCALE:g}", f"{NN_SCALE:g}"

#: Meaning of every observation field: (unit, meaning). Symbols as in docs/model.md.
FIELD_MEANINGS: dict[str, tuple[str, str]] = {
    "in_range": ("–", "robot in D0 \\ Z0 (r0 ≤ d_i0 ≤ 2R)"),
    "target_sensed": ("–", "target within the sensing radius"),
    "d_target": ("m", "d_i0, distance to the target (0 if not sensed)"),
    "alpha_target": ("rad", "α_i0, bearing of the target from the heading (0 if not sensed)"),
    "has_neighbour": ("–", "N_i ≠ ∅: the robot and another one are in range"),
    "psi_minus": ("rad", "ψ⁻_i, angular gap to the next-neighbour (the robot behind)"),
    "psi_plus": ("rad", "ψ⁺_i, angular gap from the pre-neighbour (the robot ahead)"),
    "relay_flag": ("–", "a sensed robot on a path to the target exists (finite sensing)"),
    "relay_distance": ("m", "distance d_ij to that robot"),
    "relay_bearing": ("rad", "its bearing α_ij from the heading"),
    "sin_alpha_target": ("–", "sin α_i0 (0 if not sensed)"),
    "cos_alpha_target": ("–", "cos α_i0 (0 if not sensed)"),
    "sin_relay_bearing": ("–", "sin α_ij of the relay robot (0 without one)"),
    "cos_relay_bearing": ("–", "cos α_ij of the relay robot (0 without one)"),
    "y_e_norm": ("–", "y_e / R, clipped to [−1, 1]"),
    "y_e_fine": ("–", f"y_e / {_F}, clipped: fine resolution near the orbit"),
    "sin_theta_e": ("–", "sin θ_e"),
    "cos_theta_e": ("–", "cos θ_e"),
    "theta_e_fine": ("–", f"θ_e / {_F}, clipped"),
    "dpsi_norm": ("–", "(ψ⁻ − ψ⁺) / 2π: local spacing error, independent of n"),
    "dpsi_fine": ("–", f"(ψ⁻ − ψ⁺) / {_F}, clipped"),
    "far_field": ("–", "log(1 + max(y_e, 0)/R): distance outside the orbit, never saturating"),
    "in_d0": ("–", "robot in D0 (d_i0 ≤ 2R)"),
    "d0_margin_fine": ("–", f"(2R − d_i0) / {_F}, clipped: how far inside D0's edge"),
    "nn_distance_fine": ("–", f"distance to the nearest sensed robot / {_N} m, clipped (1 without one)"),
    "nn_sin_bearing": ("–", "sin of its bearing (0 without one)"),
    "nn_cos_bearing": ("–", "cos of its bearing (0 without one)"),
    # obs_extras groups (docs/world_models.md)
    "d_target_rate": ("m/s", "measured ḋ_i0: change of the (noisy) range reading since the last fresh one, per second"),
    "alpha_target_rate": ("rad/s", "measured α̇_i0, likewise (wrapped difference)"),
    "age": ("steps", "control steps since the last fresh reading (dropout); 0 without dropout"),
    "nearest_flag": ("–", "another robot is sensed"),
    "nearest_distance": ("m", "distance d_ij to the nearest sensed robot (0 without one)"),
    "nearest_bearing": ("rad", "its bearing α_ij from the heading (0 without one)"),
    "ahead_distance": ("m", "distance to the pre-neighbour, the robot ahead whose ray defines ψ⁺ (0 without one)"),
    "ahead_bearing": ("rad", "its bearing from the heading"),
    "behind_distance": ("m", "distance to the next-neighbour, the robot behind whose ray defines ψ⁻"),
    "behind_bearing": ("rad", "its bearing from the heading"),
}

#: What each ``obs_extras`` group adds.
EXTRA_MEANINGS: dict[str, str] = {
    "rates": "the measured range and bearing rates of the target (for moving targets)",
    "age": "the age of the reading (for dropout)",
    "nearest": "the nearest sensed robot, whatever its place on the circle",
    "neighbours": "the two angular neighbours behind ψ±: distance and bearing",
}

#: Formula of every reward component (each in [−1, 1]); symbols as in docs/model.md.
REWARD_MEANINGS: dict[str, str] = {
    "orbit": "−min(\\|y_e\\| / R, 1)",
    "heading": "−\\|θ_e\\| / π",
    "spacing": "−min(\\|ψ⁻ − 2π/n\\| / π, 1) in range (ψ⁻ = 2π alone in range); −1 out of range; 0 if n = 1",
    "progress": "clip((d⁻_i0 − d_i0) / (v̄·dt), −1, 1) for a robot that was outside D0, else 0",
    "local_spacing": "−min(\\|ψ⁻ − ψ⁺\\| / π, 1) with a neighbour; −1 out of range",
    "fine_orbit": f"−min(\\|y_e\\| / {FINE:g}, 1)",
    "fine_heading": f"−min(\\|θ_e\\| / {FINE:g}, 1)",
    "fine_spacing": f"−min(\\|ψ⁻ − ψ⁺\\| / {FINE:g}, 1) with a neighbour; −1 out of range",
    "speed": "−clip(1 − v / speed_ref, 0, 1): a soft floor on the forward speed",
    "exit": "−1 on the step a robot leaves D0",
    "proximity": f"−clip(({PROX_FAR:g} − d_nn) / {PROX_SPAN:g}, 0, 1), d_nn the nearest robot's distance (m)",
    "z0": "−1 while the robot is in Z0",
}

#: The observation modes, what each adds to the previous one.
MODE_MEANINGS: dict[str, str] = {
    "raw": "the local measurements of the paper",
    "sincos": "raw plus sin/cos of the two bearings",
    "rl": "raw plus n-independent learner features",
    "rl_nn": "rl plus the nearest robot's distance and bearing (for collision avoidance)",
}


def _bound(x: float) -> str:
    for value, text in ((math.pi, "π"), (2 * math.pi, "2π"), (-math.pi, "−π")):
        if x == value:
            return text
    if math.isinf(x):
        return "∞" if x > 0 else "−∞"
    return f"{x:g}".replace("-", "−")


def observation_table() -> str:
    """Markdown: every field, its bounds and meaning, and its index in each observation mode."""
    index = {m: {name: i for i, name, _, _ in layout(m).describe()} for m in OBS_MODES}
    rows: dict[str, tuple[float, float]] = {}
    for mode in OBS_MODES:
        for _, name, lo, hi in layout(mode).describe():
            rows.setdefault(name, (lo, hi))
    order = sorted(rows, key=lambda n: [index[m].get(n, math.inf) for m in reversed(OBS_MODES)])
    out = ["| name | unit | range | meaning | " + " | ".join(f"`{m}`" for m in OBS_MODES) + " |",
           "|---|---|---|---|" + "---|" * len(OBS_MODES)]
    for name in order:
        lo, hi = rows[name]
        unit, meaning = FIELD_MEANINGS[name]
        hi_text = "sensing radius (∞ by default)" if name == "relay_distance" else _bound(hi)
        idx = " | ".join(str(index[m][name]) if name in index[m] else "–" for m in OBS_MODES)
        out.append(f"| `{name}` | {unit} | [{_bound(lo)}, {hi_text}] | {meaning} | {idx} |")
    return "\n".join(out)


def extras_table() -> str:
    """Markdown: the optional ``obs_extras`` groups, appended after the mode's fields."""
    out = ["| obs_extras group | fields | unit | range | meaning |", "|---|---|---|---|---|"]
    for group, fields in EXTRA_FIELDS.items():
        for k, (name, lo, hi) in enumerate(fields):
            unit, meaning = FIELD_MEANINGS[name]
            head = f"`{group}`: {EXTRA_MEANINGS[group]}" if k == 0 else ""
            out.append(f"| {head} | `{name}` | {unit} | [{_bound(lo)}, {_bound(hi)}] | {meaning} |")
    return "\n".join(out)


def mode_table() -> str:
    out = ["| obs_mode | size | contents |", "|---|---|---|"]
    out += [f"| `{m}` | {layout(m).dim} | {MODE_MEANINGS[m]} |" for m in OBS_MODES]
    return "\n".join(out)


def action_table() -> str:
    return "\n".join([
        "| index | name | unit | `action_mode=\"physical\"` | `action_mode=\"normalized\"` |",
        "|---|---|---|---|---|",
        "| 0 | `v` | m/s | [−v̄, v̄] | [−1, 1], × action_scale[0] (default v̄) |",
        "| 1 | `omega` | rad/s | [−ω̄, ω̄] | [−1, 1], × action_scale[1] (default ω̄) |",
    ])


def reward_table() -> str:
    """Markdown: every component with its formula and its weight in the named weight sets."""
    sets = {"default": RewardWeights(), "rl": RewardWeights.rl(), "rl_safe": RewardWeights.rl_safe()}
    out = ["| component | value | default | rl | rl_safe |", "|---|---|---|---|---|"]
    for name in REWARD_COMPONENTS:
        weights = " | ".join(f"{getattr(w, name):g}" for w in sets.values())
        out.append(f"| `{name}` | {REWARD_MEANINGS[name]} | {weights} |")
    extra = [f.name for f in dataclasses.fields(RewardWeights) if f.name not in REWARD_COMPONENTS]
    for name in extra:  # parameters of the terms, not weights
        out.append(f"| (`{name}`) | parameter of the terms | " + " | ".join(f"{getattr(w, name):g}"
                                                                             for w in sets.values()) + " |")
    return "\n".join(out)


def document() -> str:
    """The text of docs/observation.md."""
    return f"""# Observation, action and reward

Generated by `enclosing-env info --markdown > docs/observation.md` from the code (the layouts
of `core.observation`, the components of `core.reward`, the weights of `RewardWeights`); a test
keeps this file equal to that output. Symbols are those of [the model](model.md).

## Observation (per robot, float32, physical units)

Every entry is a local measurement of robot i or a function of them; an unavailable entry is 0
with its flag 0. In Python use `enclosing_env.layout(obs_mode)[name]` rather than bare indices;
the last columns give each field's index in each mode.

{mode_table()}

{observation_table()}

Optional groups, appended in this order after the mode's fields (`obs_extras=("rates", …)`,
whatever the mode; see [world_models.md](world_models.md)):

{extras_table()}

## Action (per robot)

{action_table()}

A finite action outside the box is clipped (physical saturation) and counted in
`infos[agent]["action_clipped"]` / `["clip_count"]`; NaN/inf, a wrong shape, a bool, a complex,
string or object dtype, or a missing robot raise `ValueError` naming the robot (or the dtype),
and nothing is stepped. Every adapter (PettingZoo, AEC, SB3, Gymnasium vector, TorchRL) applies
this one check (`core.sim.check_actions`); the batched ones ignore a failed robot's action,
whatever it holds.

## Reward (per robot)

r_i = Σ_k w_k · component_k, every component in [−1, 1]; all components are reported in
`infos[agent]["reward_components"]`. Weight sets: `RewardWeights()` (default),
`RewardWeights.rl()` and `RewardWeights.rl_safe()` (the named rewards of `enclosing-env train
--reward`).

{reward_table()}
"""
