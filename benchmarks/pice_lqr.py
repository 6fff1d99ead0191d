"""Offline PICE against the box-constrained optimum on seeded 2 x 3 linear systems.

Each system of :mod:`pice_tuner.lq_check` (spectral radius 0.5-1.05, process
noise 0-5 % of the state box, 15-135 exploratory samples, R_a = 1e-5 I or
1e-2 I, the action box active or inactive) is trained offline from the
identity, once per method, and scored against the optimum computed with the
true model (long-horizon MPC):

- ended: converged (||r_i - r_(i-1)|| <= eps_a) or a cycle resolved, within
  10 policy iterations;
- cost: the greedy policy's noise-free closed-loop discounted cost over the
  optimum's, from the same 16 initial states;
- gain error: ||K - K_lqr|| / ||K_lqr|| of the unconstrained gain, where the
  box is inactive (noise-free systems only: with process noise, 15-135 samples
  do not pin the gain to that precision with or without a constant in the
  basis; benchmarks/pice_noise_gain.py measures it).

The goals of issue 20: ended on >= 95 % of systems, cost <= 1.1x on >= 90 %,
gain error <= 1e-6 on the noise-free box-inactive systems.

Rows: the paper's schedule; exact evaluation with plain policy iteration (to the
cap, last iterate); the seed preset (config/tuner.yaml: exact evaluation, an
exact cycle ends in its member of lowest Q estimate); the calibrated preset
(config/tuner-calibrated.yaml) and that preset with each of its solver changes
undone in turn (its cycle_tol of 0.2 also at 0, 0.05 and 0.5; its safeguarded
secant acceleration, :func:`pice_tuner.offline.train_offline`, off; its final
check of the returned policy on a fitted linear model off); the seed preset with
that acceleration added, and with that check added; and, for scale,
the unconstrained LQR gain clipped to the box (true model, not learned). The
online rows run each preset's Algorithm 2 on the true system for 135 updates
from the identity (9 batches of 15), and the calibrated preset without its
update check (an update put in force only where the data's fitted linear model
rates it no worse, :class:`pice_tuner.online.OnlineConfig`), and that preset with
a refused update keeping the policy in force instead of retraining offline on the
same data (its refused_update, chosen on 0-59 and 60-119 alone); their first
column is the share that stopped early ("s"), the cost is the final policy's,
the last column the median number of updates put in force and the total
refused; each is also run without the early stop (its eps_b is the plant's, and
it can stop the first batch of a system whose state box is small).

Every column is given for each set of systems, side by side: by default 0-59, on
which the solver options were chosen, and 60-119, held out from the choices up to
cycle_tol (then looked at: its misses motivated the secant option). 120-239
(``--sets 120 180``) had been seen by nobody when the secant option was chosen;
system 135's divergence there motivated the final model check (chosen on 0-59),
and system 185's online outlier the update check. 240-359 (``--sets 240 300``)
had been seen by nobody before the update check.

Run: .venv/bin/python benchmarks/pice_lqr.py [--systems 60] [--sets 0 60] [--detail]
     [--methods SUBSTRING ...] [--no-online | --online SUBSTRING ...] [--readme docs/pice-lq.md]
With --readme, the output also replaces that page's block for the same command
(docs/pice-lq.md's tables are written so, never by hand).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import shlex
import sys
import time
from pathlib import Path

import numpy as np
from pice_tuner.config import load_tuner_config
from pice_tuner.lq_check import LqSystem, make_system, run_online
from pice_tuner.pice import OnlineConfig, OnlinePice, PiceConfig, train_offline

MAX_ITERATIONS = 10
LABEL = 36  # width of the row labels
SEED = load_tuner_config(preset="seed").pice_config()
CALIBRATED = load_tuner_config(preset="calibrated").pice_config()
METHODS = {
    # label: the solver (R_a is each system's own)
    "paper schedule (eq. 20-22)": dataclasses.replace(SEED, evaluation="paper", cycle_rule="none"),
    "exact, plain PI": dataclasses.replace(SEED, cycle_rule="none"),
    "seed preset": SEED,
    "calibrated preset": CALIBRATED,
    "  calibrated, H PSD": dataclasses.replace(CALIBRATED, cost_floor=False),
    "  calibrated, cycle_tol 0": dataclasses.replace(CALIBRATED, cycle_tol=0.0),
    "  calibrated, cycle_tol 0.05": dataclasses.replace(CALIBRATED, cycle_tol=0.05),
    "  calibrated, cycle_tol 0.5": dataclasses.replace(CALIBRATED, cycle_tol=0.5),
    "  calibrated, Q estimate": dataclasses.replace(CALIBRATED, cycle_estimate="q"),
    "  calibrated, no secant": dataclasses.replace(CALIBRATED, acceleration="none"),
    "  calibrated, no final check": dataclasses.replace(CALIBRATED, final_check="none"),
    "  calibrated + saturated weight 0": dataclasses.replace(CALIBRATED, saturated_weight=0.0),
    "  calibrated + saturated weight 0.1": dataclasses.replace(CALIBRATED, saturated_weight=0.1),
    "  calibrated + saturated weight 0.3": dataclasses.replace(CALIBRATED, saturated_weight=0.3),
    "seed preset + secant": dataclasses.replace(SEED, acceleration="secant"),
    "seed preset + final check": dataclasses.replace(SEED, final_check="model"),
}


def score(system: LqSystem, solver: PiceConfig) -> dict:
    config = dataclasses.replace(solver, r_a_diag=system.config.r_a_diag)
    t0 = time.perf_counter()
    result = train_offline(system.samples, config=config)
    seconds = time.perf_counter() - t0
    ended = result.ended and result.iterations <= MAX_ITERATIONS
    ratio = system.closed_loop_cost(result.policy.batch) / system.optimal_cost
    gain = system.gain_error(result.policy) if not system.box_active else float("nan")
    return {"ended": ended, "iterations": result.iterations, "ratio": ratio, "gain": gain,
            "seconds": seconds, "cycle": result.cycle, "returned": result.returned_iterate,
            "extrapolations": f"{result.extrapolations}/{result.rejected_extrapolations}"}


ONLINE_UPDATES = 135  # the seed's trial cap: 9 batches of 15
ONLINE = {
    # label: (the preset, its online settings)
    "online, seed preset": (SEED, load_tuner_config(preset="seed").online_config()),
    "online, calibrated preset": (CALIBRATED, load_tuner_config(preset="calibrated").online_config()),
    "  calibrated, no update check": (CALIBRATED, dataclasses.replace(
        load_tuner_config(preset="calibrated").online_config(), update_check="none")),
    "  calibrated, refused keeps policy": (CALIBRATED, dataclasses.replace(
        load_tuner_config(preset="calibrated").online_config(), refused_update="keep")),
}


def online_score(system: LqSystem, solver: PiceConfig, online: OnlineConfig,
                 early_stop: bool = True) -> dict:
    """Online PICE (batches of 15) on the true system from the identity; the final policy's cost.

    The state starts uniform in the state box and restarts there whenever it
    leaves it (the plant's safety reset); process noise as in the system's data
    (:func:`pice_tuner.lq_check.run_online`).
    """
    config = dataclasses.replace(solver, r_a_diag=system.config.r_a_diag)
    if not early_stop:  # eps_b is the plant's; here it can stop the first batch of a small box
        online = dataclasses.replace(online, eps_b=0.0, confidence=1.0 - 1e-12)
    learner = OnlinePice(config, online, seed=system.index)
    run_online(system, learner, ONLINE_UPDATES)
    ratio = system.closed_loop_cost(learner.policy.batch) / system.optimal_cost
    return {"ratio": ratio, "stopped": not learner.learning,
            "updates": sum(e.kind == "update" for e in learner.events),
            "refused": sum(e.kind == "refused" for e in learner.events),
            "history": "".join(ONLINE_EVENT_LETTERS[e.kind] for e in learner.events)}


ONLINE_EVENT_LETTERS = {"update": "u", "refused": "x", "stop": "s", "reactivate": "r"}  # --detail


def shares(rows: list[dict], key: str, test) -> str:
    """One share per system set, side by side: "95% 92%"."""
    return " ".join(f"{100 * np.mean([test(r[key]) for r in group]):3.0f}%" for group in rows)


def max_gain_error(systems: list[LqSystem], rows: list[dict]) -> float:
    """Largest gain error over the noise-free box-inactive systems (NaN if none)."""
    return max((r["gain"] for s, r in zip(systems, rows, strict=True) if not s.box_active and s.noise == 0),
               default=float("nan"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--systems", type=int, default=60, help="systems per set")
    parser.add_argument("--sets", type=int, nargs="+", default=[0, 60],
                        help="index of each set's first system (0: chosen on, 60: held out)")
    parser.add_argument("--detail", action="store_true",
                        help="one line per system and method (offline and online rows)")
    parser.add_argument("--methods", nargs="+", metavar="SUBSTRING",
                        help="only the offline rows whose label contains one of these")
    parser.add_argument("--no-online", action="store_true", help="leave out the online rows")
    parser.add_argument("--online", nargs="+", metavar="SUBSTRING",
                        help="only the online rows whose label contains one of these")
    parser.add_argument("--readme", metavar="PATH",
                        help="also write the output, under the command that made it, into PATH's block "
                             "marked <!-- pice_lqr:begin COMMAND --> ... <!-- pice_lqr:end -->")
    args = parser.parse_args()
    lines: list[str] = []

    def emit(line: str) -> None:
        print(line, flush=True)
        lines.append(line)
    methods = {label: solver for label, solver in METHODS.items()
               if args.methods is None or any(m in label for m in args.methods)}
    online_methods = {label: row for label, row in ONLINE.items()
                      if args.online is None or any(m in label for m in args.online)}
    t0 = time.perf_counter()
    sets = [[make_system(i) for i in range(first, first + args.systems)] for first in args.sets]
    systems = [s for group in sets for s in group]
    emit(f"sets of {args.systems} systems from " + ", ".join(f"#{f}" for f in args.sets)
          + f" (optimum by MPC in {time.perf_counter() - t0:.1f} s); box active on "
          + "/".join(str(sum(s.box_active for s in g)) for g in sets)
          + ", noise-free box-inactive "
          + "/".join(str(sum(not s.box_active and s.noise == 0 for s in g)) for g in sets))
    emit("each column: one value per set; median and worst cost over all systems")
    width = 5 * len(sets)
    emit(f"{'method':<{LABEL}} {'ended<=10':>{width}} {'cost<=1.1x':>{width}} {'median cost':>12} "
          f"{'worst cost':>11} {'max gain err':>{7 * len(sets) + 2}} {'iters med/max':>14} "
          f"{'s/system':>9}")

    def grouped(rows: list[dict]) -> list[list[dict]]:
        starts = np.cumsum([0] + [len(g) for g in sets])
        return [rows[a:b] for a, b in itertools.pairwise(starts)]

    for label, solver in methods.items():
        rows = [score(s, solver) for s in systems]
        if args.detail:
            for s, r in zip(systems, rows, strict=True):
                emit(f"  #{s.index:03d} rho {s.spectral_radius:.2f} noise {s.noise:.2f} "
                      f"n {len(s.samples):3d} R_a {s.config.r_a_diag[0]:.0e} "
                      f"{'active  ' if s.box_active else 'inactive'} iters {r['iterations']:2d} "
                      f"ended {r['ended']!s:5} cost {r['ratio']:.4g} gain {r['gain']:.2e} "
                      f"cycle {r['cycle'] or '-'} extrapolated/refused {r['extrapolations']} "
                      f"returned iterate {'last' if r['returned'] is None else r['returned']}")
        ratios = np.array([r["ratio"] for r in rows])
        gains = " ".join(f"{max_gain_error(g, gr):7.1e}" for g, gr in zip(sets, grouped(rows), strict=True))
        iterations = [r["iterations"] for r in rows]
        emit(f"{label:<{LABEL}} {shares(grouped(rows), 'ended', bool):>{width}} "
              f"{shares(grouped(rows), 'ratio', lambda v: v <= 1.1):>{width}} "
              f"{np.median(ratios):12.4f} {np.max(ratios):11.3g} {gains:>{7 * len(sets) + 2}} "
              f"{np.median(iterations):7.0f}/{max(iterations):<6d} "
              f"{np.mean([r['seconds'] for r in rows]):9.3f}")
    for (label, (solver, online)), early_stop in itertools.product(
            {} if args.no_online else online_methods.items(), (True, False)):
        rows = [online_score(s, solver, online, early_stop) for s in systems]
        label = label if early_stop else f"{label}, no early stop"
        if args.detail:
            emit("  events: u update, x refused, s stop, r reactivate")
            for s, r in zip(systems, rows, strict=True):
                emit(f"  #{s.index:03d} {'active  ' if s.box_active else 'inactive'} noise {s.noise:.2f} "
                     f"cost {r['ratio']:.4g} events {r['history']}")
        ratios = np.array([r["ratio"] for r in rows])
        stopped = shares(grouped(rows), "stopped", bool).replace("%", "%s")
        refused = sum(r["refused"] for r in rows)
        emit(f"{label:<{LABEL}} {stopped:>{width}} "
              f"{shares(grouped(rows), 'ratio', lambda v: v <= 1.1):>{width}} "
              f"{np.median(ratios):12.4f} {np.max(ratios):11.3g} {'':>{7 * len(sets) + 2}} "
              f"{np.median([r['updates'] for r in rows]):7.0f} updates"
              + (f", {refused} refused" if refused else ""))
    clipped = [{"ratio": s.closed_loop_cost(lambda x, s=s: np.clip(x @ s.K_lqr.T, -1.0, 1.0))
                / s.optimal_cost} for s in systems]
    ratios = np.array([r["ratio"] for r in clipped])
    emit(f"{'clipped LQR (true model)':<{LABEL}} {'':>{width}} "
          f"{shares(grouped(clipped), 'ratio', lambda v: v <= 1.1):>{width}} "
          f"{np.median(ratios):12.4f} {np.max(ratios):11.3g}")
    if args.readme:
        rewrite_readme(Path(args.readme), command(), lines)


def command() -> str:
    """This run's command line without its --readme option, as docs/pice-lq.md prints it."""
    argv, kept = sys.argv[1:], []
    while argv:
        arg = argv.pop(0)
        if arg == "--readme":
            argv.pop(0)
        elif not arg.startswith("--readme="):
            kept.append(shlex.quote(arg))
    return " ".join([".venv/bin/python benchmarks/pice_lqr.py", *kept])


def rewrite_readme(path: Path, cmd: str, lines: list[str]) -> None:
    """Replace the block between ``<!-- pice_lqr:begin CMD -->`` and the next end marker.

    Raises SystemExit, naming the marker, where ``path`` has no block for this command:
    a new command's block is added to the page by hand once (its two markers), its
    contents only by this function.
    """
    begin, end = f"<!-- pice_lqr:begin {cmd} -->", "<!-- pice_lqr:end -->"
    text = path.read_text()
    start = text.find(begin)
    stop = text.find(end, start)
    if start < 0 or stop < 0:
        raise SystemExit(f"{path}: no block {begin!r} ... {end!r} to rewrite")
    block = "\n".join([begin, "", "    $ " + cmd, *("    " + line for line in lines), "", ""])
    path.write_text(text[:start] + block + text[stop:])
    print(f"rewrote {path}'s block for: {cmd}")


if __name__ == "__main__":
    main()
