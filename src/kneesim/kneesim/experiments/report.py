"""Reports of the experiments: Markdown beside the seed's numbers, CSVs, PNGs in the seeds' style.

:func:`write_outcome` writes, into one folder:

* ``trials.csv``: one row per trial (per phase for ``offline-convergence``), the
  columns of :attr:`Outcome.rows`, failed trials with their ``error``;
* one CSV per series (``updates.csv``: one row per impedance update;
  ``iterations.csv``: one row per offline or DRL iteration; ``kinematics.csv``: the
  DRL agents' evaluated joint angles per gait-phase bin);
* ``timing.csv``: wall-clock times, kept apart so that the other CSVs are
  identical whatever the number of workers;
* ``provenance.json``: commit, date, cores, tuner preset and the code fingerprint
  (:mod:`kneesim.experiments.provenance`) that ``kneesim experiment check`` compares;
* ``outcome.json``: the title, setup and comparisons, from which :func:`read_outcome`
  (with ``trials.csv``) rebuilds what the summary needs, so that ``kneesim experiment
  all --stale-only`` keeps an up-to-date result instead of running it again;
* the figures (:data:`FIGURES`) and ``report.md``: the setup, each point of the
  seed beside ours with whether it matched (the rule is stated in the row and
  evaluated on the data), the trials table and the figures.

Floats are written with ``repr`` (round trip), missing values as empty cells.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from knee_fsm_ic.impedance import PHASE_NAMES

from kneesim.plots import pyplot, save_figure

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")
OUTCOME_NAME = "outcome.json"


@dataclass(frozen=True)
class Comparison:
    """One point of the seed compared with ours.

    Attributes
    ----------
    quantity : str
    seed : str
        The published value.
    ours : str
        Ours, as measured.
    matched : bool
        Whether ours meets ``criterion`` (evaluated on the data, not by hand).
    criterion : str
        The rule that decides ``matched``.
    """

    quantity: str
    seed: str
    ours: str
    matched: bool
    criterion: str


@dataclass
class Outcome:
    """Everything an experiment measured, ready to write."""

    name: str
    title: str
    rows: list[dict[str, Any]]
    series: dict[str, list[dict[str, Any]]]
    timing: list[dict[str, Any]]
    comparisons: list[Comparison]
    setup: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    figures: list[Path] = field(default_factory=list)
    provenance: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """What ``summary.json`` holds of this outcome: counts, the seed-beside-ours points, provenance."""
        return {"title": self.title, "command": self.setup.get("command"), "rows": len(self.rows),
                "failed": sum(bool(r.get("error")) for r in self.rows),
                "wall_s": self.setup.get("wall time [s]"),
                "comparisons": [{"quantity": c.quantity, "seed": c.seed, "ours": c.ours,
                                 "matched": bool(c.matched), "criterion": c.criterion}
                                for c in self.comparisons],
                "provenance": self.provenance}


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return "" if math.isnan(value) else repr(float(value))
    if isinstance(value, np.integer):
        return str(int(value))
    return str(value)


def write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    """Rows to CSV; the columns are the keys in order of first appearance."""
    columns: dict[str, None] = {}
    for row in rows:
        columns.update(dict.fromkeys(row))
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(c)) for c in columns])
    return path


def _md_table(header: list[str], body: Iterable[list[Any]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in body]
    return "\n".join(lines)


def _fmt(value: Any) -> str:
    if isinstance(value, float | np.floating):
        return "" if math.isnan(value) else f"{value:.4g}"
    return "" if value is None else str(value).replace("|", "/").replace("\n", " ")


# Trials-table columns per experiment (all columns are in trials.csv).
TABLE_COLUMNS = {
    "offline-convergence": ["trial", "phase", "samples", "iterations", "converged", "final_distance", "error"],
    "offline-data-size": ["samples", "trial", "success", "end_reason", "phases_succeeded", "n_updates",
                          "resets", "fell_at_s", "error"],
    "online-vs-pretrained": ["block", "subject", "condition", "success", "end_reason", "n_updates",
                             "phases_updated", "resets", "fell_at_s", "error"],
    "subject-matrix": ["block", "subject", "task", "condition", "success", "end_reason", "n_updates", "resets",
                       "fell_at_s", "error"],
    "robustness": ["condition", "trial", "success", "end_reason", "n_updates", "policy_updates_STF",
                   "policy_updates_STE", "policy_updates_SWF", "policy_updates_SWE", "resets", "error"],
    "population": ["subject", "kind", "task", "start", "trial", "success", "end_reason", "n_updates", "resets",
                   "missing_phase_resets", "fell_at_s", "error"],
    "drl-compare": ["agent", "trial", "env_steps", "reward_mean", "duration_mean_s", "angle_sum_deg",
                    "actuator_sum_nm", "error"],
}


def write_outcome(outcome: Outcome, out: Path) -> Path:
    """Write CSVs, figures and ``report.md`` of ``outcome`` into ``out``; returns the report path."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "trials.csv", outcome.rows)
    for name, rows in outcome.series.items():
        write_csv(out / f"{name}.csv", rows)
    write_csv(out / "timing.csv", outcome.timing)
    (out / "provenance.json").write_text(json.dumps(outcome.provenance, indent=2) + "\n")
    outcome.figures = [p for p in FIGURES[outcome.name](outcome, out) if p is not None]
    report = out / "report.md"
    report.write_text(render_report(outcome))
    # Written last: a folder with it holds a complete result (an interrupted run leaves none).
    (out / OUTCOME_NAME).write_text(json.dumps(
        {"name": outcome.name, "title": outcome.title, "setup": outcome.setup,
         "comparisons": [asdict(c) for c in outcome.comparisons]}, indent=2, default=str) + "\n")
    return report


def read_outcome(folder: Path) -> Outcome | None:
    """The outcome :func:`write_outcome` wrote into ``folder``, as far as the summary needs it.

    Rows come from ``trials.csv`` (as strings; an empty ``error`` is no error), the
    setup and comparisons from ``outcome.json``, the provenance from ``provenance.json``;
    series and timing are not read back. None when ``folder`` holds no complete result.
    """
    files = [folder / name for name in (OUTCOME_NAME, "trials.csv", "provenance.json")]
    if not all(f.is_file() for f in files):
        return None
    stored = json.loads(files[0].read_text())
    with files[1].open(newline="") as f:
        rows = list(csv.DictReader(f))
    return Outcome(stored["name"], stored["title"], rows, {}, [],
                   [Comparison(**c) for c in stored["comparisons"]], setup=stored["setup"],
                   figures=sorted(folder.glob("*.png")), provenance=json.loads(files[2].read_text()))


def render_report(outcome: Outcome) -> str:
    """The Markdown report (see the module docstring)."""
    failed = [r for r in outcome.rows if r.get("error")]
    matched = sum(c.matched for c in outcome.comparisons)
    parts = [f"# {outcome.title}", "", "## Setup", ""]
    parts += [f"- {k}: {v}" for k, v in outcome.setup.items()]
    parts += _provenance_lines(outcome.provenance)
    parts += ["", "## The seed beside ours", "",
              f"{matched} of {len(outcome.comparisons)} points match (each by the rule in its row).", "",
              _md_table(["quantity", "seed", "ours", "matched", "rule"],
                        [[c.quantity, c.seed, c.ours, "yes" if c.matched else "**no**", c.criterion]
                         for c in outcome.comparisons]), ""]
    parts += ["## What matched and what did not", ""]
    parts += [f"- {'Matched' if c.matched else 'Did not match'}: {c.quantity} (seed {c.seed}; ours {c.ours})."
              for c in outcome.comparisons]
    if failed:
        reasons: dict[str, int] = {}
        for r in failed:
            reasons[r["error"]] = reasons.get(r["error"], 0) + 1
        parts.append(f"- {len(failed)} of {len(outcome.rows)} rows failed:")
        parts += [f"  - {n} x `{e}`" for e, n in reasons.items()]
    parts += _diagnostics(outcome.rows)
    parts += [f"- {note}" for note in outcome.extra.get("notes", [])]
    parts += ["", "## Trials", ""]
    columns = [c for c in TABLE_COLUMNS[outcome.name] if any(c in r for r in outcome.rows)]
    parts += [_md_table(columns, ([r.get(c) for c in columns] for r in outcome.rows)), ""]
    parts += ["Raw data: `trials.csv`" + "".join(f", `{n}.csv`" for n in outcome.series)
              + "; wall times: `timing.csv`.", ""]
    if outcome.figures:
        parts += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in outcome.figures] + [""]
    return "\n".join(parts)


def _provenance_lines(prov: dict[str, Any]) -> list[str]:
    if not prov:
        return []
    prints = ", ".join(f"{k} {v}" for k, v in prov["fingerprint"].items())
    return [f"- commit: {prov['commit']}; date: {prov['date']}; cores: {prov['cores']}; "
            f"Python {prov['python']}", f"- tuner preset: {prov['tuner_preset']}",
            f"- code fingerprint: {prints} (`kneesim experiment check` compares it with the tree)"]


def _diagnostics(rows: list[dict[str, Any]]) -> list[str]:
    """Why tuning trials ended as they did, from the rows: success, falls, resets, last errors."""
    tuned = [r for r in rows if not r.get("error") and r.get("n_updates")]
    if not tuned:
        return []
    unsuccessful = [r for r in tuned if not r["success"]]
    falls = sum(r.get("fell_at_s") is not None for r in tuned)
    lines = [f"- Tuning trials: {len(tuned)} ran, {len(tuned) - len(unsuccessful)} reached success, "
             f"{falls} fell; safety resets {sum(r['resets'] for r in tuned)} in all."]
    if unsuccessful:
        missing = {p: sum(not r.get(f"succeeded_{p}", 0) for r in unsuccessful) for p in PHASE_NAMES}
        last = {p: np.nanmean([abs(r.get(f"last_peak_error_deg_{p}", np.nan)) for r in unsuccessful])
                for p in PHASE_NAMES}
        lines.append("- Phases that had not succeeded when a trial ended without success: "
                     + ", ".join(f"{p} {n}/{len(unsuccessful)}" for p, n in missing.items())
                     + "; mean |peak error| at their last update: "
                     + ", ".join(f"{p} {v:.1f} deg" for p, v in last.items()) + ".")
    return lines


def write_summary(outcomes: list[tuple[Path, Outcome]], path: Path, command: str, wall_s: float,
                  provenance: dict[str, Any]) -> Path:
    """``docs/results.md``: per experiment, the seed's numbers beside each preset's, linking the reports.

    Generated, never edited: ``kneesim experiment all`` writes it with ``summary.json``.
    """
    parts = ["# Results: the PICE seed's experiments on the virtual subjects", "",
             "Generated by the command below; do not edit by hand. Each experiment ran once per tuner",
             "preset: `seed` (the seed's method, the default) and `calibrated` (the project's changes).", "",
             f"- command: `{command}`", f"- wall time: {wall_s:.0f} s", *_provenance_lines(provenance), ""]
    by_name: dict[str, list[tuple[Path, Outcome]]] = {}
    for folder, outcome in outcomes:
        by_name.setdefault(outcome.name, []).append((folder, outcome))
    for runs in by_name.values():
        presets = [o.setup.get("tuner preset", "seed") for _, o in runs]
        parts += [f"## {runs[0][1].title}", ""]
        for (folder, outcome), preset in zip(runs, presets, strict=True):
            link = Path(os.path.relpath(folder / "report.md", path.parent)).as_posix()
            failed = sum(bool(r.get("error")) for r in outcome.rows)
            parts.append(f"- `{preset}`: [report]({link}), {len(outcome.rows)} rows, {failed} failed, "
                         f"{outcome.setup.get('wall time [s]')} s wall; "
                         f"reproduce: `{outcome.setup.get('command')}`")
        header = ["quantity", "seed"] + [f"ours, {p}" for p in presets] + ["reproduced"]
        body = []
        for i, c in enumerate(runs[0][1].comparisons):
            points = [o.comparisons[i] for _, o in runs]
            body.append([c.quantity, c.seed, *(q.ours for q in points),
                         ", ".join(f"{p} {'yes' if q.matched else '**no**'}" for p, q in zip(presets, points,
                                                                                                strict=True))])
        parts += ["", _md_table(header, body), ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(parts))
    return path


# ---------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------

def _save(fig, path: Path) -> Path:
    return save_figure(fig, path, dpi=110)


def _floats(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([np.nan if r.get(key) is None else float(r[key]) for r in rows])


def _fig_convergence(outcome: Outcome, out: Path) -> list[Path | None]:
    plt = pyplot()
    rows = outcome.series.get("iterations", [])
    if not rows:
        return []
    fig, ax = plt.subplots(figsize=(6, 4))
    for p, name in enumerate(PHASE_NAMES):
        for k, trial in enumerate(sorted({r["trial"] for r in rows})):
            sel = [r for r in rows if r["trial"] == trial and r["phase"] == name]
            ax.semilogy([r["iteration"] for r in sel], [max(r["distance"], 1e-12) for r in sel], "o-",
                        color=COLORS[p], ms=3, lw=1, alpha=0.8, label=name if k == 0 else None)
    ax.axhline(1e-4, color="0.4", ls="--", lw=1, label="tolerance $10^{-4}$")
    ax.set_xlabel("Number of iterations")
    ax.set_ylabel(r"$L_2$ distance $\|r^{(i)} - r^{(i-1)}\|$")
    ax.legend(fontsize=8)
    ax.set_title("(a) offline convergence (all trials)")
    return [_save(fig, out / "fig4a_offline_convergence.png")]


def _fig_data_size(outcome: Outcome, out: Path) -> list[Path | None]:
    plt = pyplot()
    ok = [r for r in outcome.rows if not r.get("error")]
    if not ok:
        return []
    sizes = outcome.extra["sizes"]
    fig, ax = plt.subplots(figsize=(5, 4))
    means = outcome.extra["means"]
    ax.bar([str(n) for n in sizes], means, color="0.7", label="mean over trials")
    for i, n in enumerate(sizes):
        vals = [r["phases_succeeded"] for r in ok if r["samples"] == n]
        ax.plot(np.full(len(vals), i) + np.linspace(-0.2, 0.2, len(vals)), vals, "ko", ms=4,
                label="trials" if i == 0 else None)
    ax.set_ylim(0, 4.2)
    ax.set_xlabel("Amount of Training Data")
    ax.set_ylabel("Number of Successful Phases")
    ax.legend(fontsize=8)
    ax.set_title("(b) no online updates")
    return [_save(fig, out / "fig4b_data_size.png")]


def _trial_series(outcome: Outcome, **match: Any) -> list[dict[str, Any]]:
    return [r for r in outcome.series.get("updates", []) if all(r.get(k) == v for k, v in match.items())]


def _fig_online(outcome: Outcome, out: Path) -> list[Path | None]:
    plt = pyplot()
    paths: list[Path | None] = []
    ok = [r for r in outcome.rows if not r.get("error") and r.get("n_updates")]
    pre = [r for r in ok if r["condition"] == "pretrained"]
    profiles = outcome.series.get("profiles", [])
    if pre and profiles:
        # Fig. 5: mean +- SD knee angle over the gait cycle with the initial and the final impedance,
        # and the target points (P_d at the cumulative durations D_d).
        fig, axes = plt.subplots(1, len(pre), figsize=(3.4 * len(pre), 3.4), squeeze=False, sharey=True)
        targets = outcome.extra.get("targets", {})
        for ax, r in zip(axes[0], pre, strict=True):
            for label, style in (("initial", "--"), ("final", "-")):
                sel = [s for s in profiles if s["block"] == r["block"] and s["profile"] == label]
                if not sel:
                    continue
                x, y, sd = _floats(sel, "percent"), _floats(sel, "angle_deg"), _floats(sel, "sd_deg")
                line, = ax.plot(x, y, style, label=f"{label.capitalize()} Profile")
                ax.fill_between(x, y - sd, y + sd, color=line.get_color(), alpha=0.2, lw=0)
            if r["subject"] in targets:
                P, D = targets[r["subject"]]
                ax.plot(100 * np.cumsum(D), P, "k*", ms=9, label="Target Points")
            ax.set_title(f"{r['block']} ({r['subject']})")
            ax.set_xlabel("Gait Cycle (%)")
        axes[0, 0].set_ylabel("Prosthetic Knee Angle (deg)")
        axes[0, 0].legend(fontsize=7)
        fig.suptitle("Fig. 5: pre-trained trials, initial vs final impedance")
        paths.append(_save(fig, out / "fig5_profiles.png"))
    first = pre[0] if pre else (ok[0] if ok else None)
    if first is None:
        return paths
    series = _trial_series(outcome, block=first["block"], condition=first["condition"])
    k = np.array([s["update"] for s in series])
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for ax, key, scale, label, tol in ((axes[0], "peak_error_deg", 1.0, "Peak Error (deg)", 1.5),
                                       (axes[1], "duration_error", 100.0, "Duration Error (% cycle)", 3.0)):
        ax.axhspan(-tol, tol, color="0.88", label="Tolerated Errors")
        for p, name in enumerate(PHASE_NAMES):
            ax.plot(k, _floats(series, f"{key}_{name}") * scale, color=COLORS[p], label=name)
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7, ncol=5)
    axes[1].set_xlabel("Number of Impedance Updates")
    fig.suptitle(f"Fig. 6: errors, {first['block']} {first['condition']}")
    paths.append(_save(fig, out / "fig6_errors.png"))
    fig, axes = plt.subplots(3, 4, figsize=(11, 6), sharex=True)
    for p, name in enumerate(PHASE_NAMES):
        for j, (par, unit) in enumerate((("K", "Stiffness (Nm/deg)"), ("theta_e", "Equilibrium (deg)"),
                                         ("C", "Damping (Nms/deg)"))):
            axes[j, p].plot(k, _floats(series, f"{par}_{name}"), color=COLORS[p])
            if p == 0:
                axes[j, p].set_ylabel(unit)
        axes[0, p].set_title(name)
        axes[2, p].set_xlabel("Number of Impedance Updates")
    fig.suptitle(f"Fig. 7: impedance, {first['block']} {first['condition']}")
    paths.append(_save(fig, out / "fig7_impedance.png"))
    return paths


def _fig_robustness(outcome: Outcome, out: Path) -> list[Path | None]:
    plt = pyplot()
    paths: list[Path | None] = []
    for r in outcome.rows:
        if r.get("error") or not r.get("n_updates") or r["condition"].endswith("(validation)") or r["trial"]:
            continue
        series = _trial_series(outcome, condition=r["condition"], trial=r["trial"])
        k = np.array([s["update"] for s in series])
        fig, axes = plt.subplots(2, 2, figsize=(9, 5), sharex=True)
        for ax, name in zip(axes.ravel(), PHASE_NAMES, strict=True):
            cost = _floats(series, f"cost_{name}")
            peak = np.nanmax(cost) if np.isfinite(cost).any() and np.nanmax(cost) > 0 else 1.0
            learning = _floats(series, f"learning_{name}") > 0
            updated = np.cumsum(_floats(series, f"policy_update_{name}")) > 0
            # Yellow: online learning on (intermediate policies); purple: learning off after an
            # online update (final policy); none: the initial policy sufficed.
            for i in range(len(k)):
                if learning[i]:
                    ax.axvspan(k[i] - 0.5, k[i] + 0.5, color="gold", alpha=0.3, lw=0)
                elif updated[i]:
                    ax.axvspan(k[i] - 0.5, k[i] + 0.5, color="tab:purple", alpha=0.2, lw=0)
            ax.plot(k, cost / peak, color="k", lw=1)
            ax.axhline(0.043 / peak, color="0.5", ls="--", lw=1, label="Cost Tolerance")
            for i in np.flatnonzero(_floats(series, f"policy_update_{name}") > 0):
                ax.axvline(k[i], color="r", lw=0.8)
            ax.set_title(name)
            ax.set_ylim(0, 1.05)
        for ax in axes[1]:
            ax.set_xlabel("Number of Impedance Updates")
        for ax in axes[:, 0]:
            ax.set_ylabel("Normalized Stage Cost")
        fig.suptitle(f"Fig. 8: {r['condition']} (red: policy updates; yellow: learning on; "
                     "purple: final policy)", fontsize=9)
        paths.append(_save(fig, out / f"fig8_{r['condition'].replace(' ', '_')}.png"))
    return paths


def _fig_matrix(outcome: Outcome, out: Path) -> list[Path | None]:
    """Updates per trial, per subject and task and condition; hollow: the trial did not succeed."""
    plt = pyplot()
    ok = [r for r in outcome.rows if not r.get("error")]
    if not ok:
        return []
    cells = list(dict.fromkeys((r["subject"], r["task"]) for r in outcome.rows))
    fig, ax = plt.subplots(figsize=(max(5.0, 0.9 * len(cells)), 3.5))
    for condition, color, dx in (("pretrained", "tab:blue", -0.15), ("random", "tab:orange", 0.15)):
        x = [cells.index((r["subject"], r["task"])) + dx for r in ok if r["condition"] == condition]
        y = [r["n_updates"] for r in ok if r["condition"] == condition]
        filled = [color if r["success"] else "none" for r in ok if r["condition"] == condition]
        ax.scatter(x, y, edgecolors=color, facecolors=filled, label=condition)
    ax.axhline(outcome.setup["update cap"], color="0.5", ls=":", lw=1, label="update cap")
    ax.set_xticks(range(len(cells)), [f"{s}\n{t.replace('_', ' ')}" for s, t in cells], fontsize=8)
    ax.set_ylabel("impedance updates (hollow: no success)")
    ax.legend(fontsize=8)
    return [_save(fig, out / "subject_matrix.png")]


def _fig_drl(outcome: Outcome, out: Path) -> list[Path | None]:
    plt = pyplot()
    rows = outcome.series.get("iterations", [])
    if not rows:
        return []
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for a, (agent, color) in enumerate((("ppo", "tab:blue"), ("ppo-cma", "tab:red"))):
        for k, trial in enumerate(sorted({r["trial"] for r in rows if r["agent"] == agent})):
            sel = [r for r in rows if r["agent"] == agent and r["trial"] == trial]
            steps = _floats(sel, "env_steps")
            label = ("PPO+IL", "PPO-CMA+IL")[a] if k == 0 else None
            axes[0].plot(steps, _floats(sel, "mean_return"), color=color, alpha=0.8, label=label)
            axes[1].plot(steps, _floats(sel, "angle_rmse_deg"), color=color, alpha=0.8, label=label)
    axes[0].set_ylabel("mean episode return")
    axes[1].set_ylabel("angle RMSE to reference (deg)")
    for ax in axes:
        ax.set_xlabel("environment steps")
        ax.legend(fontsize=8)
    return [_save(fig, out / "drl_learning_curves.png"), _fig_drl_kinematics(outcome, out)]


def _fig_drl_kinematics(outcome: Outcome, out: Path) -> Path | None:
    """Thesis Fig. 5: evaluated joint angles over the gait phase on the reference +-25 deg band."""
    plt = pyplot()
    rows = outcome.series.get("kinematics", [])
    if not rows:
        return None
    joints = list(dict.fromkeys(r["joint"] for r in rows))
    fig, axes = plt.subplots(2, 3, figsize=(12, 6))
    for ax, joint in zip(axes.flat, joints, strict=False):
        first = [r for r in rows if r["joint"] == joint and r["agent"] == rows[0]["agent"]
                 and r["trial"] == rows[0]["trial"]]
        x, ref = _floats(first, "percent"), _floats(first, "reference_deg")
        ax.fill_between(x, ref - 25.0, ref + 25.0, color="0.85", label="reference +-25 deg")
        ax.plot(x, ref, color="black", lw=1, label="reference")
        for agent, color, label in (("ppo", "tab:red", "PPO+IL"), ("ppo-cma", "tab:blue", "PPO-CMA+IL")):
            for k, trial in enumerate(sorted({r["trial"] for r in rows if r["agent"] == agent})):
                sel = [r for r in rows if r["joint"] == joint and r["agent"] == agent and r["trial"] == trial]
                ax.plot(_floats(sel, "percent"), _floats(sel, "angle_deg"), color=color, alpha=0.8,
                        label=label if k == 0 else None)
        ax.set(title=joint.replace("_", " "), xlabel="gait cycle (%)", ylabel="angle (deg)")
    axes.flat[0].legend(fontsize=7)
    return _save(fig, out / "drl_kinematics.png")


FIGURES: dict[str, Callable[[Outcome, Path], list[Path | None]]] = {
    "offline-convergence": _fig_convergence,
    "offline-data-size": _fig_data_size,
    "online-vs-pretrained": _fig_online,
    "robustness": _fig_robustness,
    "subject-matrix": _fig_matrix,
    "drl-compare": _fig_drl,
    "population": lambda outcome, out: [],  # the comparison table is the result; per-update data in CSVs
}
