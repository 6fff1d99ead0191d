"""The PICE seed's experiments (Section V) and the DRL comparison, one command each (issue 7).

``kneesim experiment NAME`` (or ``python -m kneesim.experiments.suite NAME``) with NAME one of:

``offline-convergence`` (seed Fig. 4a)
    ``--trials`` independent offline data sets of 105 samples per phase
    collected on AB1 treadmill under random behaviour policies; offline PICE
    per phase; ||r_i - r_(i-1)|| per policy iteration and the time it took.
``offline-data-size`` (seed Fig. 4b)
    One AB1 data set of 135 samples per phase, its nested subsets of 15, 45,
    75, 105 and 135; a policy trained offline on each, evaluated in
    ``--trials`` trials (default 5) from one random feasible initial impedance
    with no online update (greedy policy, no exploration); phases reaching
    success against data size.
``online-vs-pretrained`` (seed Table I, Figs. 5-7)
    ``--trials`` blocks (default 10; the seed: 3) on AB1 treadmill plus ``max(1, trials // 3)``
    on TF1 treadmill; per block a random feasible initial impedance and two
    online trials from it: random initial policies and policies pre-trained
    offline on 105 samples of the block's subject.
``robustness`` (seed Fig. 8)
    Policies pre-trained on 105 AB2 treadmill samples and validated (refined
    online) in one AB2 treadmill trial, then applied as initial policies, online
    learning on, in ``--trials`` trials (default 3) each on AB2 level ground and TF2 treadmill.
``subject-matrix`` (beyond the seed)
    Table I's comparison on every shipped subject x both tasks: per cell ``--trials``
    blocks (default 1), each a random feasible start and two trials from it (random and
    pre-trained policies, pre-trained on the cell's own subject and task).
``population`` (issue 23, not a seed experiment)
    Every subject of ``--subjects`` (a folder of subject YAMLs, e.g. from
    ``kneesim subjects sample``; default the four shipped ones) on both tasks,
    from two starts: the seed's random feasible draw (around the FSM default
    found on AB1) and a random feasible draw around the subject's own
    target-free start (``kneesim.sim.subject_start``), ``--trials`` each; from
    each start two trials, random initial policies and policies pre-trained on the
    shipped subject of the same kind and task (AB1 or TF1, collected as Table I
    collects; none of the sampled subjects' data). Success rate, updates to
    success, resets, falls and end reasons per kind of subject (AB, TF), start and
    policy, and whether pre-training needs fewer updates. With ``--initial default``
    the two starts are the default itself and the subject's start itself.
``drl-compare`` (thesis Tables V-VII)
    PPO+IL and PPO-CMA+IL (``drl_agents.train``) under the same step budget,
    ``--trials`` seeds each, each trained agent then evaluated with
    ``drl_agents.evaluate`` (mean action, the same start states for every agent).

Every trial is seeded from (``--seed``, trial index) by
:func:`kneesim.experiments.runner.trial_seed`, so the CSVs do not depend on
``--workers`` or the backend; wall times go to ``timing.csv`` only. A trial
that raises (no feasible start, a config error) is a row with its ``error``;
a fall is a row with ``fell_at_s``. ``--quick`` shrinks every budget (update
cap, data sets, DRL steps) for CI; the numbers of a quick run say nothing about
PICE. ``--targets`` replaces the packaged target features, as in ``kneesim tune``.

Outputs under ``--out/NAME``: ``report.md``, ``trials.csv``, series CSVs,
``timing.csv``, ``provenance.json`` and PNG figures (:mod:`kneesim.experiments.report`).

``kneesim experiment all --out docs/results [--readme README.md]`` (``make results``)
runs experiments 1-4 and the subject matrix and writes, beside their folders, ``docs/results/summary.json``
and ``docs/results.md`` (generated, never edited), and rewrites the README's status
block from the summary. With ``--stale-only`` (``make results`` uses it) a published
result that matches the tree's fingerprint is kept and read back, not run again: a
2-core machine can bring the set up to date one experiment at a time.
``kneesim experiment check [--out docs/results]`` says which published experiments no
longer match the tree's code fingerprint (:mod:`kneesim.experiments.provenance`), and
exits 1 if any is out of date.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from gait_sim.subject import load_subject, subject_names, subject_paths
from knee_fsm_ic.factory import REFERENCE_IMPEDANCE
from knee_fsm_ic.features import load_targets
from knee_fsm_ic.impedance import PHASE_NAMES, ImpedanceSet
from kneesim_core.config import ConfigError
from kneesim_core.phases import N_PHASES
from pice_tuner.config import PRESETS, load_tuner_config
from pice_tuner.lq_check import closed_loop_cost, discounted_lqr, fitted_model, optimal_cost
from pice_tuner.pice import make_policy, train_offline
from pice_tuner.policy_bank import PolicyBank
from pice_tuner.samples import SampleSet
from scipy.stats import bootstrap

from kneesim.experiments import provenance
from kneesim.experiments.catalog import SEED_EXPERIMENTS
from kneesim.experiments.report import Comparison, Outcome, read_outcome, write_outcome, write_summary
from kneesim.experiments.runner import Backend, make_backend, trial_seed
from kneesim.sim.subject_start import ranges_around, subject_start
from kneesim.sim.tuning import collect_samples, random_feasible_impedance, run_trial
from kneesim.sim.walk import gait_cycle_profiles, walk

MATRIX_TASKS = ("treadmill", "level_ground")


@dataclass(frozen=True)
class Budget:
    """Sizes of one run: the seed's (full) or a CI smoke run (quick).

    Attributes
    ----------
    max_updates : int
        Impedance-update cap per tuning trial (the seed: 135).
    offline_samples : int
        Samples per phase of a pre-training set (the seed: 105).
    data_sizes : tuple of int
        Offline set sizes of ``offline-data-size`` (the seed: 15 ... 135).
    collect_updates, collect_max_trials : int
        Updates per collection trial and the most collection trials per set.
    feasible_tries : int
        Candidates drawn for a random feasible initial impedance.
    drl_steps : int
        Environment steps per DRL agent and seed.
    drl_eval_episodes : int
        Evaluation episodes per trained DRL agent (the thesis: 50).
    matrix_subjects : tuple of str, optional
        Subjects of ``subject-matrix`` (default: every shipped subject).
    profile_s : float
        Simulated seconds walked for each Fig. 5 knee profile (the first two strides are dropped).
    start_strides : int
        Strides walked per candidate of a subject's own start (``kneesim.sim.subject_start``).
    """

    max_updates: int = 135
    offline_samples: int = 105
    data_sizes: tuple[int, ...] = (15, 45, 75, 105, 135)
    collect_updates: int = 30
    collect_max_trials: int = 20
    feasible_tries: int = 30
    drl_steps: int = 200_000
    drl_eval_episodes: int = 50
    matrix_subjects: tuple[str, ...] | None = None
    profile_s: float = 14.0
    start_strides: int = 15


QUICK = Budget(max_updates=3, offline_samples=4, data_sizes=(2, 4), collect_updates=6,
               collect_max_trials=2, feasible_tries=12, drl_steps=600, drl_eval_episodes=2,
               matrix_subjects=("TF1",), start_strides=4, profile_s=5.0)


@dataclass(frozen=True)
class Context:
    """What an experiment needs: its budget, seed, trial count, targets and the backend."""

    budget: Budget
    seed: int
    trials: int
    targets: str | None
    backend: Backend
    initial: str = "random"
    subjects: tuple[str, ...] = ()
    preset: str = "seed"

    def seed_of(self, index: int) -> int:
        """Seed of task ``index`` (each experiment numbers its tasks, preparation included)."""
        return trial_seed(self.seed, index)


# ---------------------------------------------------------------------------
# Tasks: module-level functions of a picklable spec (run in workers or on Ray).
# ---------------------------------------------------------------------------

def _config(preset: str | None = None):
    return load_tuner_config(preset=preset)


def collect_task(spec: dict[str, Any]) -> dict[str, Any]:
    """Collect ``n_samples`` per phase on (subject, task) and train offline on them."""
    config = _config(spec.get("preset"))
    if spec["mode"] == "default":
        data, trials = _collect_from_default(spec, config)
    else:
        data, trials = collect_samples(
            spec["subject"], spec["task"], spec["n_samples"], seed=spec["seed"],
            updates_per_trial=spec["updates"], max_trials=spec["max_trials"], config=config,
            targets_path=spec["targets"],
        )
    counts = [len(data.for_phase(p)) for p in range(N_PHASES)]
    if min(counts) < spec["n_samples"]:
        raise RuntimeError(f"{len(trials)} collection trials gave {counts} samples per phase, "
                           f"need {spec['n_samples']} (every update a safety reset?)")
    result: dict[str, Any] = {"data": data, "counts": counts, "collection_trials": len(trials)}
    if spec.get("pretrain", True):
        bank = PolicyBank(config, seed=spec["seed"])
        result.update(_offline_summary(bank.pretrain(_first_per_phase(data, spec["n_samples"]))))
        result["H"] = bank.snapshot()
    return result


def _collect_from_default(spec: dict[str, Any], config):
    """``collect_samples`` with every trial from ``knee_fsm_ic.factory.REFERENCE_IMPEDANCE``
    (``--initial default``).

    Trial i: plant and random policy seeded ``seed + i``, as in ``collect_samples``.
    """
    targets = load_targets(spec["task"], spec["targets"])
    data, trials = SampleSet.empty(), []
    for i in range(spec["max_trials"]):
        s = spec["seed"] + i
        trials.append(run_trial(spec["subject"], spec["task"], s, PolicyBank(config, seed=s),
                                REFERENCE_IMPEDANCE, max_updates=spec["updates"], config=config,
                                targets=targets))
        data = data.concatenate(trials[-1].samples())
        if min(len(data.for_phase(p)) for p in range(N_PHASES)) >= spec["n_samples"]:
            break
    return data, trials


def _first_per_phase(data, n: int):
    """The first ``n`` samples of each phase (nested subsets of one collection)."""
    keep = np.concatenate([np.flatnonzero(data.phase == p)[:n] for p in range(N_PHASES)])
    keep.sort()
    return SampleSet(data.phase[keep], data.x[keep], data.u[keep], data.g[keep], data.x_next[keep],
                     meta=dict(data.meta))


def _offline_summary(results) -> dict[str, Any]:
    return {"iterations": [r.iterations for r in results],
            "converged": [bool(r.converged) for r in results],
            "distances": [r.distances.tolist() for r in results],
            "iteration_times": [r.iteration_times.tolist() for r in results]}


def train_task(spec: dict[str, Any]) -> dict[str, Any]:
    """Offline PICE per phase on the first ``n_samples`` per phase of ``data``."""
    bank = PolicyBank(_config(spec.get("preset")), seed=spec["seed"])
    results = bank.pretrain(_first_per_phase(spec["data"], spec["n_samples"]))
    return {"H": bank.snapshot(), **_offline_summary(results)}


def initial_task(spec: dict[str, Any]) -> dict[str, Any]:
    """The initial impedance for (subject, task, seed) by ``mode``: "random" (feasible draw around
    the FSM default), "default", "subject" (the subject's own start) or "subject-random"."""
    mode = spec["mode"]
    if mode == "default":
        return {"impedance": REFERENCE_IMPEDANCE.copy(), "tries": 0}
    ranges = None  # around the FSM default (ControllerConfig.initial_ranges)
    if mode in ("subject", "subject-random"):
        start, _ = subject_start(spec["subject"], spec["task"], spec["seed"],
                                 strides=spec.get("start_strides", 15))
        if mode == "subject":
            return {"impedance": start, "tries": 0}
        ranges = ranges_around(start)
    impedance, checks = random_feasible_impedance(
        spec["subject"], spec["task"], spec["seed"], max_tries=spec["tries"],
        config=_config(spec.get("preset")), targets_path=spec["targets"], ranges=ranges)
    return {"impedance": impedance, "tries": len(checks)}


class FrozenPolicies:
    """The greedy policies of fixed Q matrices: no exploration, no online update (Fig. 4b)."""

    def __init__(self, H: np.ndarray, preset: str | None = None) -> None:
        pice = _config(preset).pice_config()
        self._policies = [make_policy(H[p], pice) for p in range(N_PHASES)]

    def record(self, phase: int, sample, reset: bool = False) -> None:
        return None

    def act(self, phase: int, x: np.ndarray) -> np.ndarray:
        return self._policies[phase](x)


def tune_task(spec: dict[str, Any]) -> dict[str, Any]:
    """One tuning trial; ``spec["policy"]`` is "random", "pretrained" (online) or "frozen".

    Returns the summary row, the per-update series and, for learning banks, the
    final Q matrices and training data (the robustness experiment's validation).
    """
    config = _config(spec.get("preset"))
    seed, policy = spec["seed"], spec["policy"]
    if policy == "random":
        bank = PolicyBank(config, seed)
    elif policy == "pretrained":
        bank = PolicyBank(config, seed, initial=spec["H"], data=spec["data"])
    elif policy == "frozen":
        bank = FrozenPolicies(spec["H"], spec.get("preset"))
    else:
        raise ValueError(f"unknown policy {policy!r}")
    series: list[dict[str, Any]] = []

    def progress(result, events) -> None:
        updated = {p for p, e in events if e.kind == "update"}
        learning = bank.learning if isinstance(bank, PolicyBank) else np.zeros(N_PHASES, bool)
        row: dict[str, Any] = {"update": result.index, "t_s": result.t, "reset": int(result.reset),
                               "reset_reason": result.reset_reason, "end_reason": result.end_reason}
        for p, name in enumerate(PHASE_NAMES):
            row[f"peak_error_deg_{name}"] = result.errors[p, 0]
            row[f"duration_error_{name}"] = result.errors[p, 1]
            row[f"cost_{name}"] = result.cost[p]
            for j, par in enumerate(("K", "theta_e", "C")):
                row[f"{par}_{name}"] = result.impedance[p, j]
            row[f"policy_update_{name}"] = int(p in updated)
            row[f"learning_{name}"] = int(learning[p])
            row[f"succeeded_{name}"] = int(result.phase_succeeded[p])
        series.append(row)

    targets = load_targets(spec["task"], spec["targets"])
    trial = run_trial(spec["subject"], spec["task"], seed, bank, spec["initial"],
                      max_updates=spec["max_updates"], progress=progress, config=config,
                      targets=targets)
    counts = [sum(1 for _, p, e in trial.events if p == q and e.kind == "update") for q in range(N_PHASES)]
    succeeded = trial.updates[-1].phase_succeeded if trial.updates else np.zeros(N_PHASES, bool)
    row = {"success": int(trial.success), "end_reason": trial.end_reason, "n_updates": trial.n_updates,
           "resets": trial.resets, "missing_phase_resets": trial.counters.missing_phase_resets,
           "fell_at_s": trial.fell_at, "sim_time_s": round(trial.sim_time_s, 3),
           "phases_succeeded": int(np.sum(succeeded)),
           "phases_updated": ",".join(str(p + 1) for p in trial.updated_phases),
           "n_phases_updated": len(trial.updated_phases),
           **{f"policy_updates_{n}": c for n, c in zip(PHASE_NAMES, counts, strict=True)},
           "end_message": trial.end_message}
    if trial.updates:
        first, last = trial.updates[0], trial.updates[-1]
        for p, name in enumerate(PHASE_NAMES):
            row[f"first_P_deg_{name}"] = first.P[p]
            row[f"last_P_deg_{name}"] = last.P[p]
            row[f"last_peak_error_deg_{name}"] = last.errors[p, 0]
            row[f"last_duration_error_{name}"] = last.errors[p, 1]
            row[f"succeeded_{name}"] = int(last.phase_succeeded[p])
    out = {"row": row, "series": series}
    if spec.get("profiles") and trial.updates:
        out["profiles"] = _profiles(spec, spec["profile_s"], {"initial": trial.initial_impedance,
                                           "final": trial.updates[-1].impedance})
    if isinstance(bank, PolicyBank):
        out["H"] = bank.snapshot()
        out["data"] = bank.training_data().filter_valid()[0]
    return out


def _profiles(spec: dict[str, Any], seconds: float, impedances: dict[str, np.ndarray]):
    """Fig. 5: knee angle over the gait cycle, mean and SD over strides, per impedance.

    Walks ``seconds`` with the reference controller on the trial's plant seed;
    the first two strides (start-up) are left out.
    """
    rows = []
    for label, impedance in impedances.items():
        _, log = walk(spec["subject"], spec["task"], seconds, spec["seed"],
                      impedance=ImpedanceSet.from_array(impedance), detector="reference")
        strides = gait_cycle_profiles(log)[2:]
        if len(strides) == 0:
            continue
        mean, sd = strides.mean(axis=0), strides.std(axis=0)
        rows += [{"profile": label, "percent": i, "angle_deg": mean[i], "sd_deg": sd[i],
                  "strides": len(strides)} for i in range(mean.size)]
    return rows


DRL_TABLE_KEYS = ("reward_mean", "reward_sd", "duration_mean_s", "duration_sd_s", "angle_sum_deg",
                  "actuator_sum_nm")


def drl_task(spec: dict[str, Any]) -> dict[str, Any]:
    """Train one DRL agent for ``steps`` and evaluate it: Tables V-VII and the learning curve."""
    # Deferred on purpose: torch and the agents are the optional drl extra, and a worker that
    # runs PICE trials (every other experiment) should not load them.
    import torch
    from drl_agents.body import LEG_JOINTS
    from drl_agents.evaluate import evaluate
    from drl_agents.train import train

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        train(spec["agent"], spec["steps"], spec["seed"], folder, echo=None)
        with open(Path(folder) / "progress.csv", newline="") as f:
            rows = list(csv.DictReader(f))
        evaluation = evaluate(folder, spec["eval_episodes"])
    if not rows:
        raise RuntimeError("training wrote no iteration")
    tables = evaluation.summary()
    # Fig. 5: the evaluated joint angles and the reference, by gait phase (empty bins left out).
    centres, mean, reference = evaluation.angle_profiles()
    kinematics = [{"percent": round(100.0 * c, 1), "joint": joint, "angle_deg": float(m[j]),
                   "reference_deg": float(r[j])}
                  for c, m, r in zip(centres, mean, reference, strict=True) if not np.isnan(m[0])
                  for j, joint in enumerate(LEG_JOINTS)]
    # Per-iteration wall times are not deterministic: dropped; the task total goes to timing.csv.
    return {"row": {"env_steps": rows[-1]["env_steps"], **{k: tables[k] for k in DRL_TABLE_KEYS}},
            "series": [{k: v for k, v in r.items() if k != "wall_s"} for r in rows],
            "kinematics": kinematics}


# ---------------------------------------------------------------------------
# Experiments
# ---------------------------------------------------------------------------

def _error_of(result: dict[str, Any]) -> str:
    return result.get("error", "")


def _trial_row(base: dict[str, Any], result: dict[str, Any]) -> dict[str, Any]:
    return {**base, **result.get("row", {}), "error": _error_of(result)}


def _mean(values) -> float:
    values = [float(v) for v in values if v is not None and v != "" and np.isfinite(float(v))]
    return float(np.mean(values)) if values else float("nan")


def _interval_text(values: list[float], seed: int) -> str:
    """``mean, median [95 % bootstrap interval of the mean]`` of ``values``, or "n/a" for none.

    The interval is scipy's BCa bootstrap (9,999 resamples, seeded) where at least three
    distinct values allow it; with fewer it is not given (a single trial has no spread).
    """
    if not values:
        return "n/a"
    text = f"{np.mean(values):.1f} mean, {np.median(values):.1f} median"
    if len(set(values)) >= 3:
        ci = bootstrap((np.asarray(values, float),), np.mean, n_resamples=9999, confidence_level=0.95,
                       random_state=np.random.default_rng(seed)).confidence_interval
        text += f" [95 % CI {ci.low:.1f}-{ci.high:.1f}]"
    return text + f" (n={len(values)})"


def _num(value: float, digits: int = 1) -> str:
    """``value`` rounded, or "n/a" where nothing was measured (NaN)."""
    return "n/a" if not np.isfinite(value) else f"{value:.{digits}f}"


def _two_cycle(distances: list[float], last: int = 5) -> bool:
    """The last ``last`` distances are equal within 1 % and not zero: iteration alternates."""
    tail = np.array(distances[-last:])
    return bool(tail.size == last and tail.min() > 0 and np.ptp(tail) <= 0.01 * tail.mean())


def offline_convergence(ctx: Context) -> Outcome:
    """Fig. 4a: ||r_i - r_(i-1)|| per offline iteration per phase, and its time, explained.

    Beside the preset's own training (trials.csv, iterations.csv), every phase's
    data are trained again with the paper's schedule and with both presets'
    solvers, and each result is scored on a linear model fitted to the data
    (solvers.csv, :func:`_solver_comparison`).
    """
    b = ctx.budget
    n = b.offline_samples
    tasks = [(collect_task, {"subject": "AB1", "task": "treadmill", "n_samples": n,
                             "seed": ctx.seed_of(i), "updates": b.collect_updates,
                             "max_trials": b.collect_max_trials, "mode": ctx.initial,
                                 "targets": ctx.targets, "preset": ctx.preset})
             for i in range(ctx.trials)]
    results = ctx.backend.map(tasks, desc="offline-convergence")
    rows, iterations, timing = [], [], []
    for i, ((_, spec), res) in enumerate(zip(tasks, results, strict=True)):
        for p, name in enumerate(PHASE_NAMES):
            ok = "iterations" in res
            rows.append({"trial": i, "seed": spec["seed"], "phase": name, "samples": n,
                         "iterations": res["iterations"][p] if ok else None,
                         "converged": int(res["converged"][p]) if ok else None,
                         "final_distance": res["distances"][p][-1] if ok and res["distances"][p] else None,
                         "error": _error_of(res)})
            if ok:
                iterations += [{"trial": i, "phase": name, "iteration": k + 1, "distance": d}
                               for k, d in enumerate(res["distances"][p])]
                timing.append({"trial": i, "phase": name,
                               "offline_time_s": float(np.sum(res["iteration_times"][p]))})
        timing.append({"trial": i, "phase": "all", "task_wall_s": res["wall_s"]})
    good = [r for r in rows if r["iterations"] is not None]
    its = [r["iterations"] for r in good]
    per_training = [sum(t["offline_time_s"] for t in timing if t.get("trial") == i and "offline_time_s" in t)
                    for i in {r["trial"] for r in good}]
    median_its = float(np.median(its)) if its else float("nan")
    comparisons = [
        Comparison("phases converged to eps_a = 1e-4", "all (4 of 4)",
                   f"{sum(r['converged'] for r in good)} of {len(good)}",
                   bool(good) and all(r["converged"] for r in good), "every trained phase converges"),
        Comparison("offline policy iterations to converge", "6",
                   f"median {median_its:g} (range {min(its, default=0)}-{max(its, default=0)})",
                   bool(its) and 3 <= median_its <= 12, "median within a factor 2 of 6"),
        Comparison("time of one offline training (4 phases) [s]", "about 10",
                   f"{_num(_mean(per_training), 2)} mean",
                   bool(per_training) and _mean(per_training) <= 20.0, "at most twice the seed's"),
    ]
    cap = _config(ctx.preset).pice.max_offline_iterations
    stalled = [r for r in good if not r["converged"] and r["iterations"] >= cap]
    cycles = sum(_two_cycle([i["distance"] for i in iterations
                             if i["trial"] == r["trial"] and i["phase"] == r["phase"]]) for r in stalled)
    notes = [f"{len(stalled)} phase trainings hit the cap of {cap} "
             f"iterations; {cycles} of them end in a two-cycle (the last 5 distances equal within 1 %: the "
             "policy alternates between two Q matrices), the others keep wandering."] if stalled else []
    solvers = _solver_comparison([(i, res) for i, res in enumerate(results) if "data" in res], n)
    notes += _solver_notes(solvers)
    return Outcome("offline-convergence", "Seed Fig. 4a: offline convergence", rows,
                   {"iterations": iterations, "solvers": solvers}, timing, comparisons,
                   extra={"notes": notes},
                   setup={"subject / task": "AB1 treadmill", "samples per phase": n,
                          "data sets (trials)": ctx.trials,
                          "collection": f"trials of {b.collect_updates} updates under random policies"})


def _solvers() -> dict[str, Any]:
    """The offline solvers Fig. 4a is explained with: the seed's schedule, the two presets'."""
    seed, calibrated = _config("seed").pice_config(), _config("calibrated").pice_config()
    return {"paper schedule": replace(seed, evaluation="paper", cycle_rule="none"),
            "seed preset": seed, "calibrated preset": calibrated}


def _solver_comparison(results: list[tuple[int, dict[str, Any]]], n: int) -> list[dict[str, Any]]:
    """Per trial, phase and solver: iterations, how training ended, and its error on a linear model.

    The model is x' = A x + B u fitted to the phase's samples by least squares; the
    error is the learned greedy policy's noise-free discounted cost on it from the
    phase's first 16 states over the box-constrained optimum on the same model
    (long-horizon MPC, :mod:`pice_tuner.lq_check`), and its gain's distance to the
    model's discounted LQR gain. Where the model has no stabilising LQR solution
    both are left empty.
    """
    rows = []
    solvers = _solvers()
    for trial, res in results:
        data = _first_per_phase(res["data"], n)
        for p, name in enumerate(PHASE_NAMES):
            phase = data.for_phase(p)
            A, B = fitted_model(phase)
            config = solvers["seed preset"]
            x0 = phase.x[:16]
            try:
                K, P = discounted_lqr(A, B, *config.cost_matrices(), config.alpha)
                optimum = optimal_cost(A, B, config, P, x0)
            except (np.linalg.LinAlgError, ValueError):
                K, P, optimum = None, None, float("nan")
            for label, solver in solvers.items():
                result = train_offline(phase, config=solver)
                ratio = gain_error = None
                if K is not None:
                    ratio = closed_loop_cost(A, B, config, P, x0, result.policy.batch) / optimum
                    gain_error = float(np.linalg.norm(result.policy.gain - K) / np.linalg.norm(K))
                rows.append({"trial": trial, "phase": name, "solver": label,
                             "iterations": result.iterations, "converged": int(result.converged),
                             "cycle": len(result.cycle), "model_cost_ratio": ratio,
                             "model_gain_error": gain_error})
    return rows


def _solver_notes(rows: list[dict[str, Any]]) -> list[str]:
    """Report lines of :func:`_solver_comparison`'s rows: each solver over all phases, then per phase.

    Per phase and solver: median iterations, how many trainings converged or
    resolved a cycle within 10, and the median cost ratio and gain error on
    the phase's fitted linear model ("n/a" where it has no LQR solution).
    """
    notes = []
    for label in _solvers():
        mine = [r for r in rows if r["solver"] == label]
        if not mine:
            continue
        ended = sum((r["converged"] or r["cycle"]) and r["iterations"] <= 10 for r in mine)
        ratios = [r["model_cost_ratio"] for r in mine if r["model_cost_ratio"] is not None]
        notes.append(f"{label}: median {np.median([r['iterations'] for r in mine]):g} iterations, "
                     f"converged or cycle resolved within 10 in {ended} of {len(mine)} phases; on a "
                     f"linear model fitted to each phase's data, closed-loop cost over the model's "
                     f"box-constrained optimum median {_num(float(np.median(ratios)) if ratios else np.nan, 3)}"
                     f" (max {_num(max(ratios, default=np.nan), 3)}); solvers.csv per phase.")
    for name in PHASE_NAMES:
        cells = []
        for label in _solvers():
            mine = [r for r in rows if r["solver"] == label and r["phase"] == name]
            if not mine:
                continue
            ended = sum((r["converged"] or r["cycle"]) and r["iterations"] <= 10 for r in mine)
            ratios = [r["model_cost_ratio"] for r in mine if r["model_cost_ratio"] is not None]
            gains = [r["model_gain_error"] for r in mine if r["model_gain_error"] is not None]
            cells.append(f"{label} {np.median([r['iterations'] for r in mine]):g} iterations "
                         f"({ended} of {len(mine)} ended within 10), model cost "
                         f"{_num(float(np.median(ratios)) if ratios else np.nan, 3)}x, gain error "
                         f"{f'{np.median(gains):.2g}' if gains else 'n/a'}")
        if cells:
            notes.append(f"{name}, medians over data sets: " + "; ".join(cells) + ".")
    return notes


def offline_data_size(ctx: Context) -> Outcome:
    """Fig. 4b: phases reaching success (no online update) against offline data size."""
    b = ctx.budget
    n_max = max(b.data_sizes)
    prep = ctx.backend.map([
        (collect_task, {"subject": "AB1", "task": "treadmill", "n_samples": n_max, "seed": ctx.seed_of(0),
                        "updates": b.collect_updates, "max_trials": b.collect_max_trials, "mode": ctx.initial,
                        "targets": ctx.targets, "preset": ctx.preset, "pretrain": False}),
        (initial_task, {"subject": "AB1", "task": "treadmill", "seed": ctx.seed_of(1),
                        "tries": b.feasible_tries, "mode": ctx.initial,
                            "targets": ctx.targets, "preset": ctx.preset}),
    ], desc="offline-data-size: data")
    data_res, init_res = prep
    prep_error = _error_of(data_res) or _error_of(init_res)
    trained: list[dict[str, Any]] = [{"error": prep_error}] * len(b.data_sizes)
    if not prep_error:
        trained = ctx.backend.map([(train_task, {"data": data_res["data"], "n_samples": n, "seed": 0})
                                   for n in b.data_sizes], desc="offline-data-size: train")
    tasks, bases = [], []
    for n, tr in zip(b.data_sizes, trained, strict=True):
        for k in range(ctx.trials):
            index = 2 + len(bases)
            base = {"samples": n, "trial": k, "seed": ctx.seed_of(index)}
            bases.append((base, _error_of(tr)))
            if not _error_of(tr):
                tasks.append((tune_task, {"subject": "AB1", "task": "treadmill", "seed": base["seed"],
                                          "policy": "frozen", "H": tr["H"], "initial": init_res["impedance"],
                                          "max_updates": b.max_updates,
                                              "targets": ctx.targets, "preset": ctx.preset}))
    results = iter(ctx.backend.map(tasks, desc="offline-data-size: trials"))
    rows, timing, series = [], [], []
    for base, error in bases:
        res = {"error": error} if error else next(results)
        rows.append(_trial_row(base, res))
        timing.append({**base, "wall_s": res.get("wall_s")})
        series += [{**base, **s} for s in res.get("series", [])]
    means = []
    for n in b.data_sizes:
        vals = [r["phases_succeeded"] for r in rows if r["samples"] == n and not r["error"]]
        means.append(_mean(vals))
    # The seed's trend: more data never fewer successful phases, and more at the largest set.
    trend = (len(means) > 1 and bool(np.isfinite(means).all()) and bool(np.all(np.diff(means) >= 0))
             and means[-1] > means[0])
    comparisons = [
        Comparison("phases reaching success vs data size", "increases (0 to 4 as data grows to 135)",
                   ", ".join(f"{n}: {_num(m, 2)}" for n, m in zip(b.data_sizes, means, strict=True)),
                   trend, "mean phases succeeded never drops with more data and ends above its start"),
        Comparison(f"phases reaching success with {n_max} samples", "4",
                   f"{_num(means[-1], 2)} mean",
                   bool(means) and means[-1] == N_PHASES, "all trials succeed in every phase"),
    ]
    setup = {"subject / task": "AB1 treadmill", "data sizes": list(b.data_sizes),
             "trials per size": ctx.trials, "update cap": b.max_updates,
             "initial impedance": "one draw (or the default), the same for every trial",
             "policy": "greedy policy of the offline Q, no exploration, no online update"}
    if prep_error:
        setup["preparation error"] = prep_error
    else:
        setup["initial impedance tries"] = init_res["tries"]
        setup["collected samples per phase"] = data_res["counts"]
    return Outcome("offline-data-size", "Seed Fig. 4b: offline data size", rows, {"updates": series},
                   timing, comparisons, setup=setup,
                   extra={"sizes": list(b.data_sizes), "means": means})


def _pretrained_vs_random(ctx: Context, blocks: list[tuple[str, str]], name: str, profiles: bool = False):
    """Per block (subject, task): a random feasible start and two online trials from it.

    One trial from random initial policies, one from policies pre-trained offline on
    ``offline_samples`` per phase collected on the block's subject and task. Returns
    the rows, timing, per-update series, Fig. 5 profiles (``profiles``: of the
    pre-trained trials, before and after) and the collections.
    """
    b = ctx.budget
    cells = sorted(set(blocks))
    prep_tasks = [(collect_task, {"subject": s, "task": t, "n_samples": b.offline_samples,
                                  "seed": ctx.seed_of(k), "updates": b.collect_updates,
                                  "max_trials": b.collect_max_trials, "mode": ctx.initial,
                                  "targets": ctx.targets, "preset": ctx.preset})
                  for k, (s, t) in enumerate(cells)]
    block_seeds = [ctx.seed_of(100 + j) for j in range(len(blocks))]
    prep_tasks += [(initial_task, {"subject": s, "task": t, "seed": seed,
                                   "tries": b.feasible_tries, "mode": ctx.initial, "targets": ctx.targets,
                                   "preset": ctx.preset})
                   for (s, t), seed in zip(blocks, block_seeds, strict=True)]
    prep = ctx.backend.map(prep_tasks, desc=f"{name}: data, starts")
    pre = dict(zip(cells, prep[:len(cells)], strict=True))
    starts = prep[len(cells):]
    tasks, bases = [], []
    for j, ((subject, task), seed, start) in enumerate(zip(blocks, block_seeds, starts, strict=True)):
        for condition in ("pretrained", "random"):
            base = {"block": f"B{j + 1}", "subject": subject, "task": task, "condition": condition,
                    "seed": seed}
            error = _error_of(start) or (_error_of(pre[subject, task]) if condition == "pretrained" else "")
            bases.append((base, error))
            if not error:
                spec = {"subject": subject, "task": task, "seed": seed, "policy": condition,
                        "initial": start["impedance"], "max_updates": b.max_updates, "targets": ctx.targets,
                        "preset": ctx.preset}
                if condition == "pretrained":
                    spec.update(H=pre[subject, task]["H"], profiles=profiles, profile_s=b.profile_s,
                                data=_first_per_phase(pre[subject, task]["data"], b.offline_samples))
                tasks.append((tune_task, spec))
    results = iter(ctx.backend.map(tasks, desc=f"{name}: trials"))
    rows, timing, series, profiles = [], [], [], []
    for base, error in bases:
        res = {"error": error} if error else next(results)
        rows.append(_trial_row(base, res))
        timing.append({**base, "wall_s": res.get("wall_s")})
        series += [{**base, **s} for s in res.get("series", [])]
        profiles += [{**base, **s} for s in res.get("profiles", [])]
    return rows, timing, series, profiles, pre


def online_vs_pretrained(ctx: Context) -> Outcome:
    """Table I and Figs. 5-7: pre-trained vs random initial policies, per block."""
    b = ctx.budget
    blocks = ([("AB1", "treadmill")] * ctx.trials + [("TF1", "treadmill")] * max(1, ctx.trials // 3))
    subjects = sorted({s for s, _ in blocks})
    rows, timing, series, profiles, collections = _pretrained_vs_random(ctx, blocks, "online-vs-pretrained",
                                                                        profiles=True)
    pre = {s: collections[s, "treadmill"] for s in subjects}
    ok = {c: [r for r in rows if r["condition"] == c and not r["error"]] for c in ("pretrained", "random")}
    succ = {c: [r for r in ok[c] if r["success"]] for c in ok}
    upd = {c: _mean(r["n_updates"] for r in succ[c]) for c in ok}
    phases = {c: _mean(r["n_phases_updated"] for r in ok[c]) for c in ok}
    stats = {c: _interval_text([float(r["n_updates"]) for r in succ[c]], ctx.seed) for c in ok}
    comparisons = [
        Comparison("trials reaching success (pre-trained / random)", "4/4 and 4/4",
                   f"{len(succ['pretrained'])}/{len(ok['pretrained'])} and "
                   f"{len(succ['random'])}/{len(ok['random'])} (of {len(blocks)} blocks)",
                   all(len(succ[c]) == len(blocks) for c in ok), "every block succeeds in both"),
        Comparison("impedance updates to success, pre-trained", "38 mean (28-43)",
                   f"{stats['pretrained']} of successful",
                   bool(np.isfinite(upd["pretrained"])) and upd["pretrained"] <= 60, "mean <= 60"),
        Comparison("impedance updates to success, random", "96 mean (53-126)",
                   f"{stats['random']} of successful",
                   bool(np.isfinite(upd["random"])) and 48 <= upd["random"] <= b.max_updates,
                   "mean within 48 and the cap"),
        Comparison("pre-trained needs fewer updates than random", "yes (58 fewer on average)",
                   f"random minus pre-trained: {_num(upd['random'] - upd['pretrained'])}",
                   bool(upd["pretrained"] < upd["random"]), "successful pre-trained mean < random mean"),
        Comparison("phases requiring policy updates (pre-trained / random)", "1 / 4 on average",
                   f"{_num(phases['pretrained'], 2)} / {_num(phases['random'], 2)}",
                   bool(phases["pretrained"] < phases["random"]), "pre-trained fewer than random"),
    ]
    target = load_targets("treadmill", ctx.targets)
    setup = {"blocks": ", ".join(f"B{j + 1} {s}" for j, (s, _) in enumerate(blocks)), "task": "treadmill",
             "pre-training samples per phase": b.offline_samples, "update cap": b.max_updates}
    for s in subjects:
        setup[f"{s} pre-training"] = (_error_of(pre[s]) or
                                      f"{pre[s]['collection_trials']} collection trials, offline iterations "
                                      f"{pre[s]['iterations']}")
    return Outcome("online-vs-pretrained", "Seed Table I, Figs. 5-7: pre-trained vs random initial policies",
                   rows, {"updates": series, "profiles": profiles}, timing, comparisons, setup=setup,
                   extra={"targets": {s: (target.peak_angle_deg, target.duration_fraction) for s in subjects}})


def subject_matrix(ctx: Context) -> Outcome:
    """Beyond the seed: Table I's comparison on every shipped subject and both tasks."""
    cells = [(s, t) for s in ctx.budget.matrix_subjects or subject_names() for t in MATRIX_TASKS]
    blocks = [cell for cell in cells for _ in range(ctx.trials)]
    rows, timing, series, _, collections = _pretrained_vs_random(ctx, blocks, "subject-matrix")
    per_cell = []
    for subject, task in cells:
        mine = [r for r in rows if (r["subject"], r["task"]) == (subject, task) and not r["error"]]
        mean = {c: _mean(r["n_updates"] if r["success"] else ctx.budget.max_updates
                         for r in mine if r["condition"] == c) for c in ("pretrained", "random")}
        per_cell.append(bool(mean["pretrained"] < mean["random"]))
    ok = [r for r in rows if not r["error"]]
    succeeded = sum(bool(r["success"]) for r in ok)
    comparisons = [
        Comparison("trials reaching success, every subject and task", "not studied (AB1, TF1 treadmill: all)",
                   f"{succeeded}/{len(ok)} ran ({len(rows) - len(ok)} failed to start)",
                   bool(ok) and all(r["success"] for r in ok), "every trial that ran succeeds"),
        Comparison("pre-trained needs fewer updates than random, per subject and task",
                   "not studied (AB1 treadmill: yes)", f"{sum(per_cell)} of {len(cells)} cells",
                   sum(per_cell) > len(cells) / 2, "in most cells (failures counted at the cap)"),
    ]
    setup = {"cells": ", ".join(f"{s} {t}" for s, t in cells), "blocks per cell": ctx.trials,
             "pre-training samples per phase": ctx.budget.offline_samples, "update cap": ctx.budget.max_updates}
    for (s, t), pre in collections.items():
        setup[f"{s} {t} pre-training"] = _error_of(pre) or f"{pre['collection_trials']} collection trials"
    return Outcome("subject-matrix", "Beyond the seed: pre-trained vs random on every subject and task",
                   rows, {"updates": series}, timing, comparisons, setup=setup)


def robustness(ctx: Context) -> Outcome:
    """Fig. 8: AB2-treadmill policies applied to AB2 level ground and TF2 treadmill."""
    b = ctx.budget
    conditions = [("AB2", "level_ground"), ("TF2", "treadmill")]
    prep = ctx.backend.map(
        [(collect_task, {"subject": "AB2", "task": "treadmill", "n_samples": b.offline_samples,
                         "seed": ctx.seed_of(0), "updates": b.collect_updates,
                         "max_trials": b.collect_max_trials, "mode": ctx.initial,
                             "targets": ctx.targets, "preset": ctx.preset}),
         (initial_task, {"subject": "AB2", "task": "treadmill", "seed": ctx.seed_of(1),
                         "tries": b.feasible_tries, "mode": ctx.initial,
                             "targets": ctx.targets, "preset": ctx.preset})]
        + [(initial_task, {"subject": s, "task": t, "seed": ctx.seed_of(10 + 10 * c + k),
                           "tries": b.feasible_tries, "mode": ctx.initial,
                               "targets": ctx.targets, "preset": ctx.preset})
           for c, (s, t) in enumerate(conditions) for k in range(ctx.trials)],
        desc="robustness: data, starts")
    data_res, val_start, starts = prep[0], prep[1], prep[2:]
    validation = {"error": _error_of(data_res) or _error_of(val_start)}
    if not validation["error"]:
        validation = ctx.backend.map([(tune_task, {
            "subject": "AB2", "task": "treadmill", "seed": ctx.seed_of(1), "policy": "pretrained",
            "H": data_res["H"], "data": _first_per_phase(data_res["data"], b.offline_samples),
            "initial": val_start["impedance"], "max_updates": b.max_updates,
                "targets": ctx.targets, "preset": ctx.preset,
        })], desc="robustness: validation")[0]
    tasks, bases = [], []
    for i, start in enumerate(starts):
        c, k = divmod(i, ctx.trials)
        subject, task = conditions[c]
        base = {"condition": f"{subject} {task}", "subject": subject, "task": task, "trial": k,
                "seed": ctx.seed_of(10 + 10 * c + k)}
        error = _error_of(validation) or _error_of(start)
        bases.append((base, error))
        if not error:
            tasks.append((tune_task, {"subject": subject, "task": task, "seed": base["seed"],
                                      "policy": "pretrained", "H": validation["H"], "data": validation["data"],
                                      "initial": start["impedance"], "max_updates": b.max_updates,
                                      "targets": ctx.targets, "preset": ctx.preset}))
    results = iter(ctx.backend.map(tasks, desc="robustness: trials"))
    rows, timing, series = [], [], []
    val_base = {"condition": "AB2 treadmill (validation)", "subject": "AB2", "task": "treadmill", "trial": 0,
                "seed": ctx.seed_of(1)}
    for base, res in [(val_base, validation)] + [(bb, {"error": e} if e else next(results)) for bb, e in bases]:
        rows.append(_trial_row(base, res))
        timing.append({**base, "wall_s": res.get("wall_s")})
        series += [{**base, **s} for s in res.get("series", [])]
    lg = [r for r in rows if r["condition"] == "AB2 level_ground" and not r["error"]]
    tf = [r for r in rows if r["condition"] == "TF2 treadmill" and not r["error"]]
    lg_updates = sum(sum(r[f"policy_updates_{n}"] for n in PHASE_NAMES) for r in lg)
    tf_other = sum(sum(r[f"policy_updates_{n}"] for n in PHASE_NAMES[1:]) for r in tf)
    tf_stf = [r["policy_updates_STF"] for r in tf]
    comparisons = [
        Comparison("AB2 level ground: policy updates needed", "0 (success after 46 updates)",
                   f"{lg_updates} in {len(lg)} trial(s); success {sum(r['success'] for r in lg)}/{len(lg)}, "
                   f"updates {_num(_mean(r['n_updates'] for r in lg))} mean",
                   bool(lg) and lg_updates == 0 and all(r["success"] for r in lg),
                   "no policy update and success in every trial"),
        Comparison("TF2 treadmill: policy updates", "3, all in STF (stop criterion after 72 updates)",
                   f"STF {tf_stf}, other phases {tf_other}; success {sum(r['success'] for r in tf)}/{len(tf)}",
                   bool(tf) and tf_other == 0 and all(0 < s <= 6 for s in tf_stf),
                   "updates only in STF, 1-6 per trial"),
    ]
    setup = {"policies": f"pre-trained on {b.offline_samples} AB2 treadmill samples per phase, validated "
                         "(refined online) in one AB2 treadmill trial",
             "conditions": ", ".join(f"{s} {t}" for s, t in conditions), "trials per condition": ctx.trials,
             "update cap": b.max_updates}
    return Outcome("robustness", "Seed Fig. 8: robustness to task and user", rows, {"updates": series},
                   timing, comparisons, setup=setup)


POPULATION_TASKS = ("treadmill", "level_ground")
POPULATION_GOAL = 0.8  # issue 23: success on >= 80 % of sampled subjects within the update cap
# Whose data pre-trains the policies a sampled subject starts from: the shipped subject of its
# kind, on the same task, collected as Table I collects it. None of the sampled subjects' data
# is used, so the pre-trained start measures what pre-training on other people buys.
POPULATION_PRETRAIN_SUBJECT = {"AB": "AB1", "TF": "TF1"}


def population(ctx: Context) -> Outcome:
    """Issue 23: tuning success over a folder of subjects, both tasks, two starting procedures,
    from random and from pre-trained initial policies (paired: the same start for both)."""
    b = ctx.budget
    subjects = list(ctx.subjects) or subject_names()
    starts = ("default", "subject") if ctx.initial == "default" else ("random", "subject-random")
    cells = [(s, t, start, k) for s in subjects for t in POPULATION_TASKS for start in starts
             for k in range(ctx.trials)]
    bases = []
    for i, (subject, task, start, k) in enumerate(cells):
        loaded = load_subject(subject)
        kind = "TF" if loaded.residual_limb.kind == "transfemoral" else "AB"
        bases.append({"subject": loaded.name, "kind": kind, "task": task, "start": start, "trial": k,
                      "seed": ctx.seed_of(i), "path": subject})
    pretrain_cells = sorted({(POPULATION_PRETRAIN_SUBJECT[base["kind"]], base["task"]) for base in bases})
    prep = ctx.backend.map(
        [(collect_task, {"subject": s, "task": t, "n_samples": b.offline_samples, "seed": ctx.seed_of(1000 + k),
                         "updates": b.collect_updates, "max_trials": b.collect_max_trials,
                         "mode": ctx.initial, "targets": ctx.targets, "preset": ctx.preset})
         for k, (s, t) in enumerate(pretrain_cells)]
        + [(initial_task, {"subject": base["path"], "task": base["task"], "seed": base["seed"],
                           "tries": b.feasible_tries, "mode": base["start"], "targets": ctx.targets,
                           "start_strides": b.start_strides, "preset": ctx.preset}) for base in bases],
        desc="population: pre-training, starts")
    pre = dict(zip(pretrain_cells, prep[:len(pretrain_cells)], strict=True))
    initials = prep[len(pretrain_cells):]
    tasks, trials = [], []
    for base, start in zip(bases, initials, strict=True):
        collection = pre[POPULATION_PRETRAIN_SUBJECT[base["kind"]], base["task"]]
        for condition in ("pretrained", "random"):
            error = _error_of(start) or (_error_of(collection) if condition == "pretrained" else "")
            trials.append(({**base, "condition": condition}, error))
            if error:
                continue
            spec = {"subject": base["path"], "task": base["task"], "seed": base["seed"], "policy": condition,
                    "initial": start["impedance"], "max_updates": b.max_updates, "targets": ctx.targets,
                    "preset": ctx.preset}
            if condition == "pretrained":
                spec.update(H=collection["H"], data=_first_per_phase(collection["data"], b.offline_samples))
            tasks.append((tune_task, spec))
    results = iter(ctx.backend.map(tasks, desc="population: trials"))
    rows, timing, series = [], [], []
    for base, error in trials:
        res = {"error": error} if error else next(results)
        base = {k: v for k, v in base.items() if k != "path"}
        rows.append(_trial_row(base, res))
        timing.append({**base, "wall_s": res.get("wall_s")})
        series += [{**base, **s} for s in res.get("series", [])]
    comparisons = []
    for kind in ("AB", "TF"):
        for start in starts:
            for condition in ("random", "pretrained"):
                mine = [r for r in rows if (r["kind"], r["start"], r["condition"]) == (kind, start, condition)]
                if mine:
                    comparisons.append(_population_success(kind, start, condition, mine, b.max_updates))
        mine = [r for r in rows if r["kind"] == kind]
        if mine:
            # Failures count at the cap, as in the subject matrix: a policy that never succeeds is not faster.
            mean = {c: _mean(r["n_updates"] if r.get("success") else b.max_updates
                             for r in mine if r["condition"] == c and not r["error"])
                    for c in ("pretrained", "random")}
            comparisons.append(Comparison(
                f"{kind} subjects: pre-trained needs fewer updates than random",
                "no seed number; issue 23 goal",
                f"mean {_num(mean['pretrained'])} against {_num(mean['random'])} (failures at the cap)",
                bool(mean["pretrained"] < mean["random"]), "pre-trained mean < random mean"))
    setup = {"subjects": f"{len(subjects)} ({', '.join(sorted({r['subject'] for r in rows}))})",
             "tasks": ", ".join(POPULATION_TASKS), "starts": ", ".join(starts),
             "trials per subject, task and start": ctx.trials,
             "policies": "random and pre-trained initial policies from the same start, online PICE",
             "update cap": b.max_updates, "pre-training samples per phase": b.offline_samples,
             "calibration": "the method is calibrated on the shipped subjects; this reports on others"}
    for (s, t), collection in pre.items():
        setup[f"pre-training on {s} {t}"] = (_error_of(collection) or
                                             f"{collection['collection_trials']} collection trials, offline "
                                             f"iterations {collection['iterations']}")
    return Outcome("population", "Issue 23: tuning a virtual population", rows, {"updates": series},
                   timing, comparisons, setup)


def _population_success(kind: str, start: str, condition: str, rows: list[dict[str, Any]],
                        cap: int) -> Comparison:
    """Success rate, updates to success, resets, falls and end reasons of one kind, start and policy."""
    ok = [r for r in rows if r.get("success")]
    rate = len(ok) / len(rows)
    updates = [r["n_updates"] for r in ok]
    spread = f"median {np.median(updates):.0f} ({min(updates)}-{max(updates)})" if updates else "none"
    ended = Counter(r.get("end_reason") or "error" for r in rows)
    return Comparison(
        f"{kind} subjects, {start} start, {condition} policies: success within {cap} updates",
        f"no seed number; issue 23 goal >= {POPULATION_GOAL:.0%}",
        f"{len(ok)}/{len(rows)} ({rate:.0%}); updates to success {spread}; resets "
        f"{sum(r.get('resets') or 0 for r in rows)}; falls "
        f"{sum(r.get('fell_at_s') is not None for r in rows)}; ended: "
        + ", ".join(f"{k} {n}" for k, n in sorted(ended.items())),
        rate >= POPULATION_GOAL, f"success rate >= {POPULATION_GOAL:.0%}")


def drl_compare(ctx: Context) -> Outcome:
    """Thesis Tables V-VII: PPO+IL vs PPO-CMA+IL under one step budget, several seeds."""
    steps = ctx.budget.drl_steps
    bases = [{"agent": a, "trial": k, "seed": ctx.seed_of(k), "steps": steps}
             for a in ("ppo", "ppo-cma") for k in range(ctx.trials)]
    results = ctx.backend.map([(drl_task, {**b, "eval_episodes": ctx.budget.drl_eval_episodes}) for b in bases],
                              desc="drl-compare")
    rows, series, kinematics, timing = [], [], [], []
    for base, res in zip(bases, results, strict=True):
        rows.append(_trial_row(base, res))
        series += [{**base, **s} for s in res.get("series", [])]
        kinematics += [{**base, **k} for k in res.get("kinematics", [])]
        timing.append({**base, "wall_s": res.get("wall_s")})
    ok = {a: [r for r in rows if r["agent"] == a and not r["error"]] for a in ("ppo", "ppo-cma")}
    m = {key: {a: _mean(r.get(key) for r in ok[a]) for a in ok}
         for key in ("reward_mean", "duration_mean_s", "angle_sum_deg", "actuator_sum_nm")}

    def pair(key: str, digits: int = 2) -> str:
        return f"PPO-CMA+IL {_num(m[key]['ppo-cma'], digits)} vs PPO+IL {_num(m[key]['ppo'], digits)}"

    angles = m["angle_sum_deg"]
    comparisons = [
        Comparison("mean episode reward (Table V)", "PPO-CMA+IL 240.7 vs PPO+IL 51.8", pair("reward_mean"),
                   bool(m["reward_mean"]["ppo-cma"] > m["reward_mean"]["ppo"]), "PPO-CMA+IL higher"),
        Comparison("mean episode duration [s] (Table V)", "PPO-CMA+IL 2.03 vs PPO+IL 0.72",
                   pair("duration_mean_s"),
                   bool(m["duration_mean_s"]["ppo-cma"] > m["duration_mean_s"]["ppo"]), "PPO-CMA+IL longer"),
        Comparison("sum of mean joint-angle differences [deg] (Table VI; ours: 6 planar joints)",
                   "similar: 126.7 vs 126.0 deg", pair("angle_sum_deg", 1),
                   bool(abs(angles["ppo-cma"] - angles["ppo"]) <= 0.1 * max(angles["ppo-cma"], angles["ppo"])),
                   "within 10 % of each other"),
        Comparison("sum of mean actuator usage (Table VII; ours: joint torques [Nm])",
                   "PPO+IL 12.7 % larger (fibre forces)", pair("actuator_sum_nm", 1),
                   bool(m["actuator_sum_nm"]["ppo"] > m["actuator_sum_nm"]["ppo-cma"]), "PPO+IL larger"),
    ]
    return Outcome("drl-compare", "Thesis Tables V-VII: PPO+IL vs PPO-CMA+IL", rows,
                   {"iterations": series, "kinematics": kinematics},
                   timing, comparisons, setup={"steps per agent and seed": steps, "seeds": ctx.trials,
                                               "evaluation episodes": ctx.budget.drl_eval_episodes})


@dataclass(frozen=True)
class Experiment:
    """A registered experiment: its function and its default number of trials."""

    run: Callable[[Context], Outcome]
    default_trials: int


# One entry per name of kneesim.experiments.catalog.SUMMARIES (their --help lines are there).
EXPERIMENTS: dict[str, Experiment] = {
    "offline-convergence": Experiment(offline_convergence, 3),
    "offline-data-size": Experiment(offline_data_size, 5),
    # Ten blocks, not the seed's three, so that the mean updates have a usable interval.
    "online-vs-pretrained": Experiment(online_vs_pretrained, 10),
    "robustness": Experiment(robustness, 3),
    "subject-matrix": Experiment(subject_matrix, 1),
    "drl-compare": Experiment(drl_compare, 3),
    "population": Experiment(population, 1),
}


def run_experiment(name: str, out: str | Path, trials: int | None = None, workers: int = 1, seed: int = 0,
                   ray: str | None = None, quick: bool = False, targets: str | None = None,
                   backend: Backend | None = None, initial: str = "random",
                   subjects: str | None = None, preset: str = "seed") -> Outcome:
    """Run experiment ``name`` and write its report, CSVs and figures under ``out``.

    Parameters
    ----------
    name : str
        A key of :data:`EXPERIMENTS`.
    out : path-like
        Output folder (created).
    trials : int, optional
        Trials (data sets, blocks, seeds: see the module docstring); default per experiment.
    workers : int
        Local worker processes (or CPUs of a local Ray instance).
    seed : int
        Experiment seed; trial seeds derive from (seed, trial index).
    ray : str, optional
        Ray address or "local"; default: local processes.
    quick : bool
        CI budget (:data:`QUICK`).
    targets : str, optional
        Targets YAML replacing the packaged one.
    initial : {"random", "default"}
        Initial impedance of every trial and collection trial: a random feasible draw
        (the seed's protocol) or ``knee_fsm_ic.factory.REFERENCE_IMPEDANCE`` (as ``kneesim tune --initial``).
    backend : Backend, optional
        An open backend to reuse (then ``workers`` and ``ray`` are ignored and it is not closed).
    subjects : str, optional
        ``population`` only: a folder of subject YAMLs, or one subject (name or YAML); each is
        loaded (validated) before any trial starts. Default: the shipped subjects.
    preset : str
        Tuner preset (a key of :data:`pice_tuner.config.PRESETS`) of every trial.
    """
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}: {', '.join(EXPERIMENTS)}")
    experiment = EXPERIMENTS[name]
    trials = experiment.default_trials if trials is None else trials
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    if initial not in ("random", "default"):
        raise ValueError(f"initial must be 'random' or 'default', got {initial!r}")
    if subjects is not None and name != "population":
        raise ValueError(f"--subjects is for the population experiment; {name} uses the seed's subjects")
    subject_files = tuple(subject_paths(subjects)) if subjects is not None else ()
    if targets is not None:
        load_targets("treadmill", targets)  # a bad file is one clear ConfigError, not N failed trials
    own = backend is None
    backend = backend or make_backend(workers, ray)
    t0 = time.perf_counter()
    try:
        ctx = Context(QUICK if quick else Budget(), seed, trials, targets, backend, initial, subject_files,
                      preset)
        outcome = experiment.run(ctx)
    finally:
        if own:
            backend.close()
    outcome.setup.update({"command": _command(name, trials, workers, seed, ray, quick, targets, initial,
                                              subjects, preset),
                          "tuner preset": preset,
                          "initial impedance of every trial": (
                              "see starts" if name == "population" else "random feasible draw"
                              if initial == "random" else "knee_fsm_ic.factory.REFERENCE_IMPEDANCE"),
                          "seed": seed, "budget": "quick (CI smoke run)" if quick else "the seed's",
                          "targets": targets or "packaged (knee_fsm_ic/config/targets.yaml)",
                          "wall time [s]": round(time.perf_counter() - t0, 1)})
    outcome.provenance = provenance.provenance(preset)
    write_outcome(outcome, Path(out))
    return outcome


def _command(name: str, trials: int | None, workers: int, seed: int, ray: str | None, quick: bool,
             targets: str | None, initial: str, subjects: str | None = None, preset: str = "seed") -> str:
    parts = ["kneesim experiment", name, *[f"--trials {trials}"] * (trials is not None), f"--workers {workers}",
             f"--seed {seed}"]
    parts += [f"--ray {ray}"] * bool(ray) + ["--quick"] * quick + [f"--targets {targets}"] * bool(targets)
    parts += [f"--initial {initial}"] * (initial != "random") + [f"--subjects {subjects}"] * bool(subjects)
    parts += [f"--preset {preset}"] * (preset != "seed")
    return " ".join(parts)


def _published(presets) -> list[str]:
    """The folders ``all`` writes under its ``--out``: one per preset and experiment."""
    return [f"{preset}/{name}" for preset in presets for name in SEED_EXPERIMENTS]


def _check(results_dir: Path) -> int:
    """``kneesim experiment check``: 0 when every published seed experiment matches the tree."""
    status = provenance.check(results_dir, _published(PRESETS))
    for name, stale in status:
        state = ("up to date" if not stale else "missing" if stale == ["missing"]
                 else f"out of date ({', '.join(stale)} changed)")
        print(f"{name}: {state}")
    return 1 if any(stale for _, stale in status) else 0


def _run(args: argparse.Namespace) -> int:
    if args.name == "check":
        return _check(Path(args.out))
    # ``all`` runs every seed experiment once per preset, side by side, unless --preset names one.
    if args.name == "all":
        presets = [args.preset] if args.preset else list(PRESETS)
        runs = [(preset, name) for preset in presets for name in SEED_EXPERIMENTS]
    else:
        presets = [args.preset or "seed"]
        runs = [(presets[0], args.name)]
    out = Path(args.out)
    outcomes = []
    t0 = time.perf_counter()
    current = provenance.fingerprint(provenance.PICE_COMPONENTS) if args.stale_only else {}
    try:
        backend = make_backend(args.workers, args.ray)
    except (RuntimeError, ValueError) as error:
        print(f"kneesim experiment: {error}", file=sys.stderr)
        return 2
    try:
        for preset, name in runs:
            folder = out / preset / name if args.name == "all" else out
            kept = _kept(folder, _command(name, args.trials, args.workers, args.seed, args.ray, args.quick,
                                          args.targets, args.initial, args.subjects, preset), current) \
                if args.stale_only else None
            if kept is not None:
                outcomes.append((folder, kept))
                print(f"{name} ({preset}): up to date, kept -> {folder / 'report.md'}")
                continue
            outcome = run_experiment(name, folder, args.trials, args.workers, args.seed, args.ray, args.quick,
                                     args.targets, backend=backend, initial=args.initial,
                                     subjects=args.subjects, preset=preset)
            outcomes.append((folder, outcome))
            failed = sum(bool(r.get("error")) for r in outcome.rows)
            print(f"{name}: {len(outcome.rows)} rows ({failed} failed), "
                  f"{sum(bool(c.matched) for c in outcome.comparisons)}/{len(outcome.comparisons)} "
                  f"points match the seed -> {folder / 'report.md'}")
    except (ConfigError, ValueError) as error:
        print(f"kneesim experiment: {error}", file=sys.stderr)
        return 2
    finally:
        backend.close()
    if args.name == "all":
        _write_all(args, out, presets, outcomes, time.perf_counter() - t0)
    return 0


def _kept(folder: Path, command: str, current: dict[str, str]) -> Outcome | None:
    """The published outcome in ``folder`` if it is complete, matches ``current`` (the tree's
    :func:`provenance.fingerprint` of :data:`provenance.PICE_COMPONENTS`, hashed once a run) and
    was run with the settings of ``command`` (where it ran, ``--workers`` and ``--ray``, changes
    no number). A run with ``--targets`` keeps nothing: the fingerprint does not cover that file.
    """
    recorded = read_outcome(folder)
    if (recorded is None or "--targets" in command or provenance.stale_components(recorded.provenance, current)
            or _settings(str(recorded.setup.get("command"))) != _settings(command)):
        return None
    return recorded


def _settings(command: str) -> list[str]:
    """``command``'s words without ``--workers N`` and ``--ray ADDRESS``."""
    words = command.split()
    return [w for i, w in enumerate(words) if w not in ("--workers", "--ray")
            and (i == 0 or words[i - 1] not in ("--workers", "--ray"))]


def _write_all(args: argparse.Namespace, out: Path, presets: list[str], outcomes: list[tuple[Path, Outcome]],
               wall_s: float) -> None:
    """``summary.json``, ``results.md`` beside ``out`` and, with ``--readme``, the README's status block.

    The summary holds, per experiment, each preset's outcome: the seed's method and the
    project's changes side by side.
    """
    command = (_command("all", args.trials, args.workers, args.seed, args.ray, args.quick, args.targets,
                        args.initial) + f" --out {out}" + (f" --preset {args.preset}" if args.preset else ""))
    prov = provenance.provenance(",".join(presets))
    experiments: dict[str, dict[str, Any]] = {name: {} for name in SEED_EXPERIMENTS}
    for folder, outcome in outcomes:
        experiments[outcome.name][folder.parent.name] = outcome.summary()
    summary = {"command": command, "wall_s": round(wall_s, 1), "provenance": prov, "presets": presets,
               "experiments": experiments}
    out.mkdir(parents=True, exist_ok=True)
    (out / provenance.SUMMARY_NAME).write_text(json.dumps(summary, indent=2) + "\n")
    results_md = write_summary(outcomes, out.with_suffix(".md") if out.name else out / "results.md", command,
                               wall_s, prov)
    print(f"summary -> {out / provenance.SUMMARY_NAME}, {results_md}")
    if args.readme:
        provenance.rewrite_readme(args.readme, summary)
        print(f"status block -> {args.readme}")


def run_command(args: argparse.Namespace) -> int:
    """``kneesim experiment NAME``; its arguments are in :mod:`kneesim.cli.parser`."""
    if args.out is None:
        defaults = {"all": "out/experiment", "check": "docs/results"}
        args.out = defaults.get(args.name, f"out/experiment/{args.name}")
    return _run(args)


if __name__ == "__main__":  # python -m kneesim.experiments.suite NAME ...: the same as kneesim experiment
    from kneesim.cli import main

    sys.exit(main(["experiment", *sys.argv[1:]]))
