"""The leaderboard, built only from results files (``experiments.results``).

``pages(docs, out)`` writes, from a list of (file name, results document) of one protocol
version and split:

* ``leaderboard.md``: the headline table (IQM safe success over every task and over the
  test-only ones, IQM success, median convergence time, each with its 95 % interval; the
  training seeds), the per-task safe-success table with Wilson intervals, what learning adds
  per task family (``learning_adds``), and every per-task figure;
* ``leaderboard.csv``: one row per (entry, task);
* ``profiles.png``: performance profiles of safe success; ``safe_success.png``: the heat map.

``ROWS`` lists the entries of the published leaderboard (``enclosing-env bench --leaderboard``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import protocol
from .results import safe_success
from .scoring import performance_profile, probability_of_improvement

#: The published rows: (ENTRY, --wrap, --wrap-params) — every built-in controller bare (the
#: ceccarelli variant included), the strongest scripted laws with the filter and with estimator
#: and filter, and each committed learned model (three training seeds) bare, with the filter, and
#: with both.
#: The three scripted laws with the highest IQM safe success with both components on the
#: validation split (docs/leaderboard/validation.md: 77, 62 and 56 %; cyclic_pursuit 42 %).
STRONG_SCRIPTED = ("hybrid_smooth", "hybrid_safe", "moving_target")
#: The estimator's orbit speed-up is off around a scripted law: on validation it never helped one
#: (moving_target 56 % with it off, 25 % on; hybrid_smooth 77 / 76 %; hybrid_safe 62 / 64 %).
SCRIPTED_ESTIMATOR = {"estimator": {"speedup": 1.0}}
#: Each committed learner family (``training.learners.LEARNERS``, every seed pooled) and the
#: compositions it is shown in: bare and behind the filter; the fine-tuned PPO (the committed
#: entry) and the recurrent policy also inside estimator and filter (the estimator's defaults,
#: chosen for ``ppo_world``; docs/leaderboard/validation.md).
LEARNED: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("baselines/models/ppo_world", ("none", "safety_filter", "estimator,safety_filter")),
    ("baselines/models/sb3_ppo", ("none", "safety_filter")),
    ("baselines/models/sb3_rppo", ("none", "safety_filter", "estimator,safety_filter")),
    ("baselines/models/benchmarl_mappo", ("none", "safety_filter")),
    ("baselines/models/benchmarl_ippo", ("none", "safety_filter")),
    ("baselines/models/benchmarl_masac", ("none", "safety_filter")),
)


def rows() -> list[tuple[str, str, str | None]]:
    from ..policies.registry import BUILTIN_POLICIES

    out: list[tuple[str, str, str | None]] = [(p, "none", None) for p in BUILTIN_POLICIES]
    estimator = json.dumps(SCRIPTED_ESTIMATOR, sort_keys=True)
    for p in STRONG_SCRIPTED:
        out += [(p, "safety_filter", None), (p, "estimator,safety_filter", estimator)]
    for m, wraps in LEARNED:
        out += [(m, w, None) for w in wraps]
    return out


# ---------------------------------------------------------------------- formatting
def _pct(r: Mapping[str, Any] | None) -> str:
    if not r or r.get("rate") is None:
        return "–"
    lo, hi = r["ci"]
    return f"{100 * r['rate']:.0f} [{100 * lo:.0f}, {100 * hi:.0f}]"


def _iv(v: Mapping[str, Any] | None, spec: str = ".2f", scale: float = 1.0) -> str:
    if not v or v.get("value") is None:
        return "–"
    lo, hi = v["ci"]
    if lo is None or hi is None:
        return format(v["value"] * scale, spec)
    return f"{format(v['value'] * scale, spec)} [{format(lo * scale, spec)}, {format(hi * scale, spec)}]"


def _f(v: Any, spec: str) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _seeds(doc: Mapping[str, Any]) -> str:
    tr = doc.get("training")
    return "—" if not tr else ", ".join(str(s) for s in tr["seeds"])


def headline(docs: Sequence[tuple[str, Mapping[str, Any]]]) -> str:
    """The headline table, best IQM safe success first. The IQM drops the lowest quarter of the
    (run, task) scores, so the last column counts the tasks on which the entry never succeeded
    safely: an entry can top the IQM and still fail a few tasks outright."""
    order = sorted(docs, key=lambda nd: -nd[1]["aggregate"]["iqm_safe_success_all"]["value"])
    has_novel = any("iqm_safe_success_test_only" in d["aggregate"] for _, d in docs)
    head = ["entry", "training seeds", "IQM safe success (%)"]
    if has_novel:
        head.append("… test-only tasks (%)")
    head += ["IQM success (%)", "median convergence (s)", "tasks at 0 % safe"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, d in order:
        a = d["aggregate"]
        cells = [f"`{d['entry']['name']}`", _seeds(d), _iv(a["iqm_safe_success_all"], ".0f", 100)]
        if has_novel:
            cells.append(_iv(a.get("iqm_safe_success_test_only"), ".0f", 100))
        zero = sum(v["summary"]["safe_success"]["k"] == 0 for v in d["tasks"].values())
        cells += [_iv(a["iqm_success_all"], ".0f", 100), _iv(a["convergence_time_median"], ".1f"),
                  f"{zero} of {len(d['tasks'])}"]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def task_table(docs: Sequence[tuple[str, Mapping[str, Any]]], key: str = "safe_success") -> str:
    """Entries × tasks of one rate, each with its Wilson 95 % interval (%)."""
    names = list(docs[0][1]["tasks"])
    out = ["| entry | " + " | ".join(names) + " |", "|" + "---|" * (len(names) + 1)]
    for _, d in docs:
        out.append(f"| `{d['entry']['name']}` | "
                   + " | ".join(_pct(d["tasks"][t]["summary"][key]) for t in names) + " |")
    return "\n".join(out) + "\n"


def details(docs: Sequence[tuple[str, Mapping[str, Any]]]) -> str:
    """Every per-task figure: one table per task."""
    out = []
    for t in docs[0][1]["tasks"]:
        out += [f"\n### {t}\n", "| entry | success | safe success | success 0.01 | t_conv median (s) "
                "| t_conv restricted mean (s) | steady \\|y_e\\| (m) | spacing e_ψ (rad) | closest pair (m) "
                "| pair < 5 cm | D0 exit | Z0 entry | effort |", "|" + "---|" * 13]
        for _, d in docs:
            s = d["tasks"][t]["summary"]
            out.append(f"| `{d['entry']['name']}` | {_pct(s['success'])} | {_pct(s['safe_success'])} "
                       f"| {_pct(s['success_fine'])} | {_iv(s['convergence_time_median'], '.1f')} "
                       f"| {_f(s['convergence_time_restricted_mean'], '.1f')} | {_f(s['steady_y_error_mean'], '.3f')} "
                       f"| {_f(s['final_spacing_error_mean'], '.3f')} | {_f(s['min_distance_min'], '.3f')} "
                       f"| {_pct(s['pair_below_5cm'])} | {_pct(s['d0_exit'])} | {_pct(s['z0_entry'])} "
                       f"| {_f(s['control_effort_mean'], '.3g')} |")
    return "\n".join(out) + "\n"


def _composition(d: Mapping[str, Any]) -> tuple[str, ...]:
    return tuple(c["name"] for c in d["entry"]["composition"])


def learning_adds(docs: Sequence[tuple[str, Mapping[str, Any]]]) -> list[dict[str, Any]]:
    """Per learned entry and task family: the learned entry against the best scripted entry with
    the same components (by IQM safe success over the family's tasks), with the probability of
    improvement P(learned > scripted) and its 95 % interval."""
    learned = [(n, d) for n, d in docs if d["entry"]["kind"] == "model"]
    scripted = [(n, d) for n, d in docs if d["entry"]["kind"] != "model"]
    fams: dict[str, list[str]] = {}
    for t in docs[0][1]["tasks"]:
        fams.setdefault(protocol.task(t).family, []).append(t)
    out = []
    for _, ld in learned:
        peers = [d for _, d in scripted if _composition(d) == _composition(ld)]
        if not peers:
            continue
        for fam, names in fams.items():
            def score(d: Mapping[str, Any], names: list[str] = names) -> float:
                return float(np.mean([safe_success(d["tasks"][t]["runs"]).mean() for t in names]))
            best = max(peers, key=score)
            p, lo, hi = probability_of_improvement([safe_success(ld["tasks"][t]["runs"]) for t in names],
                                                   [safe_success(best["tasks"][t]["runs"]) for t in names])
            out.append({"learned": ld["entry"]["name"], "family": fam, "tasks": ", ".join(names),
                        "scripted": best["entry"]["name"], "learned_safe": score(ld), "scripted_safe": score(best),
                        "poi": p, "poi_ci": (lo, hi)})
    return out


def adds_sentence(row: Mapping[str, Any]) -> str:
    """One sentence per (learned entry, family) of ``learning_adds``."""
    lo, hi = row["poi_ci"]
    if lo > 0.5:
        verdict = "learning adds safe success"
    elif hi < 0.5:
        verdict = "learning loses safe success"
    else:
        verdict = "the intervals do not tell them apart"
    return (f"{row['family']} ({row['tasks']}): `{row['learned']}` {100 * row['learned_safe']:.0f} % against "
            f"`{row['scripted']}` {100 * row['scripted_safe']:.0f} %, P(learned > scripted) = {row['poi']:.2f} "
            f"[{lo:.2f}, {hi:.2f}]: {verdict}.")


def csv_rows(docs: Sequence[tuple[str, Mapping[str, Any]]]) -> list[dict[str, Any]]:
    out = []
    for _, d in docs:
        for t, v in d["tasks"].items():
            s = v["summary"]
            row: dict[str, Any] = {"entry": d["entry"]["name"], "task": t, "family": protocol.task(t).family,
                                   "seeds": _seeds(d), "episodes": s["episodes"]}
            for k in ("success", "safe_success", "success_fine", "pair_below_5cm", "d0_exit", "z0_entry"):
                row[k] = s[k]["rate"]
                row[k + "_lo"], row[k + "_hi"] = s[k]["ci"]
            cm = s["convergence_time_median"]
            row["convergence_time_median"] = cm["value"]
            row["convergence_time_median_lo"], row["convergence_time_median_hi"] = cm["ci"]
            for k in ("convergence_time_restricted_mean", "steady_y_error_mean", "steady_theta_error_mean",
                      "final_spacing_error_mean", "min_distance_min", "control_effort_mean"):
                row[k] = s[k]
            out.append(row)
    return out


def plot_profiles(docs: Sequence[tuple[str, Mapping[str, Any]]], path: str | Path) -> Path:
    """Performance profiles of safe success: the share of (run, task) scores above τ."""
    from ..render.plots import new_figure, save_figure

    taus = np.linspace(0.0, 1.0, 101)
    fig, ax = new_figure(1, 1, figsize=(7.5, 5.0))
    for _, d in docs:
        prof = performance_profile([safe_success(v["runs"]) for v in d["tasks"].values()], taus)
        ax.plot(taus, prof, label=d["entry"]["name"], lw=1.4)
    ax.set_xlabel("safe success threshold τ")
    ax.set_ylabel("share of (run, task) scores > τ")
    ax.set_title(f"Performance profiles, {docs[0][1]['protocol']['version']} ({docs[0][1]['evaluation']['split']})")
    ax.legend(fontsize=6, loc="lower left")
    return save_figure(fig, path, dpi=110)


def plot_heatmap(docs: Sequence[tuple[str, Mapping[str, Any]]], path: str | Path) -> Path:
    from ..render.plots import new_figure, save_figure

    names = list(docs[0][1]["tasks"])
    a = np.array([[d["tasks"][t]["summary"]["safe_success"]["rate"] for t in names] for _, d in docs], dtype=float)
    fig, ax = new_figure(1, 1, figsize=(2.5 + 0.55 * len(names), 1.5 + 0.32 * len(docs)))
    ax.imshow(a, vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            ax.text(j, i, f"{100 * a[i, j]:.0f}", ha="center", va="center", fontsize=6)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(len(docs)))
    ax.set_yticklabels([d["entry"]["name"] for _, d in docs], fontsize=7)
    ax.grid(False)
    ax.set_title("Safe success (%) per task")
    return save_figure(fig, path, dpi=110)


FILES = ("leaderboard.md", "leaderboard.csv", "profiles.png", "safe_success.png")


def markdown(docs: Sequence[tuple[str, Mapping[str, Any]]], note: str = "") -> str:
    d0 = docs[0][1]
    ev = d0["evaluation"]
    adds = learning_adds(docs)
    out = [f"# Leaderboard: {d0['protocol']['version']}, {ev['split']} split\n",
           f"Starts: the {ev['stream']} streams of seed {ev['seed']}; {len(d0['tasks'])} tasks; every figure "
           "with its 95 % interval: IQM over (run, task) scores with a stratified bootstrap (tasks as strata; "
           "training seeds and episodes resampled), rates with Wilson intervals pooled over seeds, median "
           "convergence times with a bootstrap. Safe success: success held for the final 5 s with no pair "
           "closer than 0.05 m, no D0 exit and no Z0 entry, at physics resolution.\n",
           "## Headline\n", headline(docs)]
    if adds:
        out += ["## What learning adds, per task family\n",
                "Each learned entry against the best scripted law with the same components (by mean safe "
                "success over the family's tasks); P(learned > scripted) over runs and tasks, with a bootstrap "
                "95 % interval.\n"]
        out += [f"- {adds_sentence(r)}" for r in adds]
        out.append("")
    out += ["## Safe success per task (%, Wilson 95 %)\n", task_table(docs),
            "## Success per task (%, Wilson 95 %)\n", task_table(docs, "success"),
            "## Every figure\n", details(docs)]
    out.append("\nThe closest pair is the minimum over all episodes (an extreme, with no interval); its rate "
               "column (pair < 5 cm) has one. Means are over every episode of every seed.\n")
    if note:
        out.append(note + "\n")
    out.append("Files: " + ", ".join(f"`{n}`" for n, _ in docs) + "\n")
    return "\n".join(out)


def pages(docs: Sequence[tuple[str, Mapping[str, Any]]], out: str | Path, note: str = "") -> list[Path]:
    """Write the leaderboard's files (``FILES``) into ``out``; returns their paths."""
    from ..reporting import write_rows_csv

    out = Path(out)
    md = out / "leaderboard.md"
    md.write_text(markdown(docs, note))
    rows_ = csv_rows(docs)
    csv = write_rows_csv(rows_, out / "leaderboard.csv", tuple(rows_[0]))
    return [md, csv, plot_profiles(docs, out / "profiles.png"), plot_heatmap(docs, out / "safe_success.png")]
