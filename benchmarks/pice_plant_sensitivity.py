"""How each phase's knee features respond to one lab-sized impedance step, against their noise.

For each phase (STF, STE, SWF, SWE) and each of its parameters (K, theta_e, C), walks the
closed loop (:func:`kneesim.sim.walk.walk`: the plant with ``--person``, the FSM with
``--detector``) at the default impedance and with that one parameter moved by
``+-k`` of the seed's action steps (``--multiples``, default 2 and 4 steps each way; the
steps are the seed tuner's ``scaling.action_step``: dK 0.05 Nm/deg, d theta_e 0.5 deg, 1 deg
in SWF, dC 0.0005 Nms/deg, pice-parameters.md), every walk on the same plant seed. Per walk
the phase's features (knee_fsm_ic.features: peak P [deg], duration D [% of the stride])
are averaged over its valid strides after the first two; the change per step is the slope
of a straight line fitted to those means against k (least squares over the 2m + 1 points,
with its standard error from the residuals), so one walk's noise does not make the figure.

The noise it is set against is what the tuner sees per update: the standard deviation of a
mean of ``window_strides`` (4) consecutive valid strides at the default, from the
non-overlapping 4-stride blocks of one ``--noise-seconds`` walk. ``step / noise`` below 1
means one action step moves the feature by less than the noise of one update's mean.

Also prints issue 19's three expected directions from the same fits: raising STF K lowers
the stance flexion peak (P_STF), raising SWF theta_e raises the swing peak (P_SWF), raising
SWE C delays terminal extension (D_SWE longer); "resolved" when the slope is more than two
standard errors from zero.

The default impedance: knee_fsm_ic.factory.PUBLISHED_IMPEDANCE for the reactive person, the
FSM's configured one (controller.yaml) for the scripted person. A parameter value outside
the controller's bounds is left out of its fit; a walk that falls is left out and named.

Run: .venv/bin/python benchmarks/pice_plant_sensitivity.py [--person reactive|scripted]
     [--reactive-gains both_tasks|...] [--subject AB1] [--task treadmill] [--seconds 30]
     [--noise-seconds 120] [--multiples 2 4] [--seed 0] [--only SWF:K SWE:K] [--markdown]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np
from knee_fsm_ic.factory import PUBLISHED_IMPEDANCE
from knee_fsm_ic.features import StrideFeatures
from knee_fsm_ic.impedance import PHASE_NAMES, ImpedanceSet
from knee_fsm_ic.settings import load_controller_config
from kneesim.sim.walk import walk
from pice_tuner.config import load_tuner_config
from plant_physiology import REACTIVE_GAINS, SKIP_STRIDES

PARAMETERS = ("K", "theta_e", "C")
PARAMETER_UNITS = ("Nm/deg", "deg", "Nms/deg")
PERSONS = ("reactive", "scripted")
DEFAULT_GAINS = "both_tasks"
# Issue 19's expected directions: (phase, parameter column, feature "P" or "D", its sign, words).
EXPECTED = (
    (0, 0, "P", -1, "raising STF K lowers the stance flexion peak"),
    (2, 1, "P", +1, "raising SWF theta_e raises the swing peak"),
    (3, 2, "D", +1, "raising SWE C delays terminal extension"),
)


@dataclass(frozen=True)
class Walked:
    """The valid strides' features of one walk after the first two: P [deg] and D [% of the
    stride], each shape (n, 4), and when each stride ended [s], shape (n,); ``fell_at`` [s] and
    ``fall_reason`` if the person fell."""

    P: np.ndarray
    D: np.ndarray
    ends: np.ndarray
    fell_at: float | None
    fall_reason: str | None

    def until(self, seconds: float) -> Walked:
        """The strides that ended within ``seconds`` [s]: those of a walk that long (the plant
        and the controller are deterministic per seed)."""
        kept = self.ends <= seconds
        return Walked(self.P[kept], self.D[kept], self.ends[kept], self.fell_at, self.fall_reason)


@dataclass(frozen=True)
class Slope:
    """Fitted change of one feature per action step, its standard error, and the points used."""

    per_step: float
    se: float
    points: int


def features(strides: list[StrideFeatures]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P [deg] and D [% of the stride] of the valid strides, each shape (n, 4), and their ends [s]."""
    valid = [s for s in strides if s.valid]
    P = np.array([s.peak_angle_deg for s in valid]).reshape(-1, 4)
    D = 100.0 * np.array([s.duration_fraction for s in valid]).reshape(-1, 4)
    return P, D, np.array([s.t_start + s.duration_s for s in valid])


def walk_features(args: argparse.Namespace, impedance: np.ndarray, seconds: float) -> Walked:
    """Walk ``impedance`` (4, 3) for ``seconds`` [s]; its strides after the first two."""
    _, log = walk(args.subject, args.task, seconds, seed=args.seed, person=args.person,
                  impedance=ImpedanceSet.from_array(impedance), detector=args.detector,
                  reactive_gains=REACTIVE_GAINS[args.reactive_gains])
    return Walked(*features(log.strides[SKIP_STRIDES:]), log.fell_at, log.fall_reason)


def block_noise(values: np.ndarray, block: int) -> float:
    """Standard deviation of the means of non-overlapping ``block``-stride runs of ``values`` (n,)."""
    n = values.size // block
    if n < 2:
        return math.nan
    return float(np.std(values[:n * block].reshape(n, block).mean(axis=1), ddof=1))


def fit_slope(multiples: np.ndarray, means: np.ndarray) -> Slope:
    """Least-squares slope of ``means`` against ``multiples`` (both (n,)) and its standard error."""
    keep = np.isfinite(means)
    k, y = multiples[keep], means[keep]
    if k.size < 2 or np.ptp(k) == 0:
        return Slope(math.nan, math.nan, int(k.size))
    centred = k - k.mean()
    slope = float(centred @ (y - y.mean()) / (centred @ centred))
    if k.size < 3:
        return Slope(slope, math.nan, int(k.size))
    residual = y - y.mean() - slope * centred
    se = float(math.sqrt(residual @ residual / (k.size - 2) / (centred @ centred)))
    return Slope(slope, se, int(k.size))


def default_impedance(person: str) -> np.ndarray:
    """The person's default impedance (4, 3): published for the reactive, the FSM's for the scripted."""
    if person == "scripted":
        return load_controller_config().impedance.to_set().as_array()
    return PUBLISHED_IMPEDANCE.copy()


def measure(args: argparse.Namespace) -> dict:
    """Every fit of the table, the noise at the default, and the walks that fell."""
    base = default_impedance(args.person)
    steps = load_tuner_config().action_step
    window = load_tuner_config().loop.window_strides
    bounds = load_controller_config().impedance_bounds.to_bounds()
    noise_walk = walk_features(args, base, max(args.noise_seconds, args.seconds))
    if noise_walk.fell_at is not None:
        raise SystemExit(f"the default impedance fell at {noise_walk.fell_at:.1f} s "
                         f"({noise_walk.fall_reason}): no noise to measure")
    noise = {kind: np.array([block_noise(values[:, p], window) for p in range(4)])
             for kind, values in (("P", noise_walk.P), ("D", noise_walk.D))}
    # The default's point of every fit: the strides of a --seconds walk.
    short = noise_walk.until(args.seconds)
    base_mean = {"P": short.P.mean(axis=0), "D": short.D.mean(axis=0)}
    multiples = sorted({0, *args.multiples, *(-m for m in args.multiples)})
    rows, falls = [], []
    for phase in range(4):
        for column in range(3):
            if args.only and f"{PHASE_NAMES[phase]}:{PARAMETERS[column]}" not in args.only:
                continue
            ks, means = [], {"P": [], "D": []}
            for k in multiples:
                impedance = base.copy()
                impedance[phase, column] += k * steps[phase, column]
                if k == 0:
                    walked_mean = base_mean
                else:
                    if ImpedanceSet.from_array(impedance).violation(bounds) is not None:
                        continue
                    walked = walk_features(args, impedance, args.seconds)
                    if walked.fell_at is not None or walked.P.shape[0] == 0:
                        falls.append(f"{PHASE_NAMES[phase]} {PARAMETERS[column]} "
                                     f"{impedance[phase, column]:.4g}: "
                                     + (f"fell at {walked.fell_at:.1f} s ({walked.fall_reason})"
                                        if walked.fell_at is not None else "no valid stride"))
                        continue
                    walked_mean = {"P": walked.P.mean(axis=0), "D": walked.D.mean(axis=0)}
                ks.append(k)
                for kind in means:
                    means[kind].append(walked_mean[kind][phase])
            fits = {kind: fit_slope(np.array(ks, float), np.array(means[kind])) for kind in means}
            rows.append({"phase": phase, "column": column, "step": steps[phase, column],
                         "range": (min(ks), max(ks)), **fits})
            print(f"  {PHASE_NAMES[phase]} {PARAMETERS[column]}: {len(ks)} points, "
                  f"P {fits['P'].per_step:+.3f} deg/step, D {fits['D'].per_step:+.3f} %/step",
                  flush=True)
    return {"rows": rows, "noise": noise, "base": base, "base_mean": base_mean, "falls": falls,
            "noise_strides": noise_walk.P.shape[0], "window": window, "short_strides": short.P.shape[0]}


def _ratio(slope: Slope, noise: float) -> str:
    value = abs(slope.per_step) / noise if noise > 0 else math.nan
    return "-" if not math.isfinite(value) else f"{value:.2f}"


def _signed(slope: Slope, unit: str) -> str:
    if not math.isfinite(slope.per_step):
        return "-"
    se = f" +- {slope.se:.3f}" if math.isfinite(slope.se) else ""
    return f"{slope.per_step:+.3f}{se} {unit}"


def report(args: argparse.Namespace, result: dict, markdown: bool) -> str:
    """The table (markdown or plain text) and the three expected directions."""
    noise, window = result["noise"], result["window"]
    gains = f", gains {args.reactive_gains}" if args.person == "reactive" else ""
    lines = [f"{args.person} person{gains}, {args.subject} {args.task}, FSM ({args.detector}), plant seed "
             f"{args.seed}; walks of {args.seconds:g} s ({result['short_strides']} valid strides at the "
             f"default after the first {SKIP_STRIDES}), fits over {sorted(set(args.multiples))} steps "
             f"each way; "
             f"noise: SD of {window}-stride means, {result['noise_strides']} strides of a "
             f"{max(args.noise_seconds, args.seconds):g} s walk at the default", ""]
    header = ("phase", "parameter", "step", "peak change / step", f"peak noise ({window} strides)",
              "step / noise", "duration change / step", f"duration noise ({window})", "step / noise")
    table = []
    for row in result["rows"]:
        p, c = row["phase"], row["column"]
        table.append((PHASE_NAMES[p], f"{PARAMETERS[c]} = {result['base'][p, c]:g}",
                      f"{row['step']:g} {PARAMETER_UNITS[c]}", _signed(row["P"], "deg"),
                      f"{noise['P'][p]:.2f} deg", _ratio(row["P"], noise["P"][p]),
                      _signed(row["D"], "%"), f"{noise['D'][p]:.2f} %", _ratio(row["D"], noise["D"][p])))
    if markdown:
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(cells) + " |" for cells in table]
    else:
        widths = [max(len(h), *(len(r[i]) for r in table)) for i, h in enumerate(header)]
        lines += ["  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True))]
        lines += ["  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)) for r in table]
    below = sum(1 for row in result["rows"] for kind in ("P", "D")
                if abs(row[kind].per_step) < noise[kind][row["phase"]])
    lines += ["", f"{below} of {2 * len(result['rows'])} feature changes per step are below the noise of a "
              f"{window}-stride mean (step / noise < 1)."]
    lines += ["", "Expected directions (issue 19), from the fits above:"]
    by_key = {(r["phase"], r["column"]): r for r in result["rows"]}
    for phase, column, kind, sign, words in EXPECTED:
        if (phase, column) not in by_key:
            continue
        slope = by_key[(phase, column)][kind]
        unit = "deg" if kind == "P" else "%"
        verdict = ("expected" if slope.per_step * sign > 0 else "WRONG") + " sign"
        resolved = math.isfinite(slope.se) and abs(slope.per_step) > 2 * slope.se
        lines.append(f"{'- ' if markdown else '  '}{words}: {_signed(slope, unit)} per step, {verdict}, "
                     f"{'resolved' if resolved else 'not resolved'} (|slope| {'>' if resolved else '<='} 2 SE)")
    if result["falls"]:
        lines += ["", "Left out (fell): " + "; ".join(result["falls"])]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--person", choices=PERSONS, default="reactive")
    parser.add_argument("--reactive-gains", choices=REACTIVE_GAINS, default=DEFAULT_GAINS,
                        help="the reactive person's gains (benchmarks/plant_physiology.py's names)")
    parser.add_argument("--subject", default="AB1")
    parser.add_argument("--task", default="treadmill")
    parser.add_argument("--detector", default="ds", help="the FSM's detector (or reference)")
    parser.add_argument("--seconds", type=float, default=30.0, help="per walk [s]")
    parser.add_argument("--noise-seconds", type=float, default=120.0, help="the default's noise walk [s]")
    parser.add_argument("--multiples", nargs="+", type=int, default=[2, 4],
                        help="action steps each way fitted (0 is always included)")
    parser.add_argument("--seed", type=int, default=0, help="plant seed of every walk")
    parser.add_argument("--only", nargs="+", metavar="PHASE:PARAMETER",
                        help="only these rows, e.g. SWF:K SWE:K (a rerun at other --multiples)")
    parser.add_argument("--markdown", action="store_true", help="a markdown table (the README's)")
    args = parser.parse_args()
    known = {f"{phase}:{name}" for phase in PHASE_NAMES for name in PARAMETERS}
    if args.only and not set(args.only) <= known:
        unknown = ", ".join(sorted(set(args.only) - known))
        parser.error(f"--only takes {', '.join(sorted(known))}; got {unknown}")
    if any(m <= 0 for m in args.multiples):
        parser.error("--multiples must be positive (each is tried both ways)")
    print(report(args, measure(args), args.markdown))


if __name__ == "__main__":
    main()
