"""The ``kneesim subjects`` subcommands: ``sample`` a virtual population.

Its arguments are in :mod:`kneesim.cli.parser`.
"""

from __future__ import annotations

import argparse
import sys

from gait_sim.population import load_population, sample_subjects, write_subjects
from kneesim_core.config import ConfigError


def sample(args: argparse.Namespace) -> int:
    """``kneesim subjects sample``: 0 written, 2 bad input."""
    try:
        population = load_population(args.population)
        written = write_subjects(sample_subjects(args.n, args.seed, args.kind, population), args.out)
    except (ConfigError, ValueError, OSError) as error:
        print(f"kneesim subjects sample: {error}", file=sys.stderr)
        return 2
    print(f"{'subject':>12} {'H m':>5} {'M kg':>5} {'limb':>5} {'device':>6} {'cadence':>7} "
          f"{'CV %':>5} {'friction':>8} {'ankle':>6}")
    for _, s in written:
        p = s.prosthesis
        print(f"{s.name:>12} {s.body.height_m:5.2f} {s.body.mass_kg:5.1f} "
              f"{s.residual_limb.length_fraction:5.2f} {p.device_mass_kg:6.2f} "
              f"{s.gait.cadence_scale:7.3f} {100 * s.gait.stride_time_cv:5.2f} "
              f"{p.knee_coulomb_friction_nm:8.2f} {p.ankle_stiffness_nm_per_rad:6.0f}")
    print(f"{len(written)} subjects ({args.kind}, seed {args.seed}) -> {args.out}")
    return 0
