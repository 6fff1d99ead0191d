"""The ``kneesim subjects`` subcommands: ``sample`` a virtual population.

Registered on the umbrella parser by :func:`add_cli` (``kneesim.cli``).
"""

from __future__ import annotations

import argparse
import sys


def _sample(args: argparse.Namespace) -> int:
    from gait_sim.population import load_population, sample_subjects, write_subjects
    from kneesim_core.config import ConfigError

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


def add_cli(commands: argparse._SubParsersAction) -> None:
    """Register ``subjects sample`` on the umbrella parser."""
    subjects = commands.add_parser(
        "subjects", help="virtual subjects: sample a population",
        description="Virtual subjects beyond the shipped AB1, AB2, TF1, TF2.",
    )
    verbs = subjects.add_subparsers(dest="verb", required=True, metavar="VERB")
    sample = verbs.add_parser(
        "sample", help="draw N subjects from the population distributions; write their YAMLs",
        description="Draw N subjects of one kind from the population distributions of "
        "gait_sim/config/population.yaml (height and BMI per sex, residual-limb length, device "
        "mass, gait variability, knee friction, ankle stiffness; each with its source), write "
        "DIR/<name>.yaml and load each back with the subject loader, like a shipped subject. "
        "Subject i of a seed is the same whatever N is. Use a file with --subject, or the folder "
        "where a command takes a folder of subjects.",
    )
    sample.add_argument("--n", type=int, required=True, help="number of subjects")
    sample.add_argument("--seed", type=int, default=0, help="population seed")
    sample.add_argument("--kind", required=True, choices=["ab", "tf"],
                        help="ab: able-bodied with a bypass adapter; tf: transfemoral")
    sample.add_argument("--out", required=True, help="folder for the subject YAMLs")
    sample.add_argument("--population", default=None,
                        help="population YAML (default: the packaged config/population.yaml)")
    sample.set_defaults(run=_sample)
