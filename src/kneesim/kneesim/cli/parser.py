"""Every argument of the ``kneesim`` command line, and which function runs each subcommand.

Each subcommand names the function that runs it as ``"module:function"``; :func:`kneesim.cli.main`
imports that module only when the subcommand runs. The modules import what they need at their
top (the plant, the controllers, the tuner, rclpy, torch), so this module imports none of them:
``kneesim --help`` and a mistyped argument cost no more than argparse. The choices that name
the project's parts come from modules that import nothing heavy either
(:mod:`knee_fsm_ic.controller_kinds`, :mod:`pice_tuner.presets`,
:mod:`kneesim.experiments.catalog`).
"""

from __future__ import annotations

import argparse

from knee_fsm_ic.controller_kinds import CONTROLLERS
from pice_tuner.presets import PRESETS

from kneesim.experiments.catalog import SUMMARIES
from kneesim.ros_tools import launch


def build_parser() -> argparse.ArgumentParser:
    """The ``kneesim`` parser; each subcommand's ``run`` default is its ``"module:function"``."""
    parser = argparse.ArgumentParser(
        prog="kneesim",
        description="Emulate a powered knee prosthesis: a walking plant, its FSM impedance "
        "controller and the PICE tuner.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_walk(commands)
    _add_topic(commands)
    _add_bag(commands)
    launch.add_cli(commands)
    _add_drl(commands)
    _add_subjects(commands)
    _add_tuning(commands)
    _add_experiment(commands)
    return parser


def _add_walk(commands: argparse._SubParsersAction) -> None:
    walk = commands.add_parser(
        "walk", help="walk a virtual subject with fixed impedance; per-stride table and plots",
        description="Walk a virtual subject with the default impedance under the FSM impedance "
        "controller (or the ground-truth-phase reference), print a per-stride table (stride "
        "time, feature angles, loading peak) and the detected gait events against the ground "
        "truth, and write two PNGs: the knee angle against percent gait cycle (mean +- SD) with "
        "the detected phase boundaries, the normative curve and the target points, above a time "
        "trace of the last seconds on the detected phases; and the per-stride features P, D "
        "against their targets.",
    )
    walk.add_argument("--subject", default="AB1", help="AB1, AB2, TF1, TF2 or a subject YAML")
    walk.add_argument("--task", default="treadmill", choices=["treadmill", "level_ground"])
    walk.add_argument("--seconds", type=float, default=60.0, help="simulated time [s]")
    walk.add_argument("--seed", type=int, default=0, help="seed of variability and noise")
    walk.add_argument("--detector", default="ds", choices=CONTROLLERS,
                      help="FSM gait-event detector: ds (Dempster-Shafer, default) or threshold "
                      "(the lab's hard rules); reference: phases from the simulator's ground truth")
    walk.add_argument("--person", default="scripted", choices=["scripted", "reactive", "reflex"],
                      help="the plant's person: scripted (reference-stride playback, default), "
                      "reactive (SIMBICON-style) or reflex (Geyer-Herr muscle reflexes), both "
                      "physics-driven (issue 19) and at the published-range impedance")
    walk.add_argument("--out", default="out/walk", help="folder for the plots")
    walk.set_defaults(run="kneesim.cli.walk:run")


def _add_topic(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("topic", help="inspect live topics (list, echo, hz)",
                                 description="Inspect a live graph with rclpy's graph API (the native "
                                 "stand-ins for ros2 topic).")
    sub = parser.add_subparsers(dest="topic_command", required=True, metavar="ACTION")
    common = {"--domain-id": {"type": int, "help": "ROS domain id (default: ROS_DOMAIN_ID)"}}
    lst = sub.add_parser("list", help="names and types of the graph's topics")
    lst.add_argument("--wait", type=float, default=3.0, help="time [s] given to discovery")
    lst.add_argument("-v", "--verbose", action="store_true", help="also publisher and subscriber counts")
    ech = sub.add_parser("echo", help="print messages of a topic as YAML-like text")
    ech.add_argument("topic")
    ech.add_argument("--count", type=int, help="exit after this many messages")
    ech.add_argument("--wait", type=float, default=5.0, help="most time [s] to wait for a publisher")
    rate = sub.add_parser("hz", help="receive rate of a topic, min/max/std of intervals")
    rate.add_argument("topic")
    rate.add_argument("--window", type=float, default=5.0, help="averaging window [s]")
    rate.add_argument("--duration", type=float, help="stop after this long [s] (default: Ctrl-C)")
    rate.add_argument("--wait", type=float, default=5.0, help="most time [s] to wait for a publisher")
    rate.add_argument("--use-sim-time", action="store_true",
                      help="time the arrivals (and the window) on /clock's sim time instead of wall time")
    for action in (lst, ech, rate):
        for flag, options in common.items():
            action.add_argument(flag, **options)
    parser.set_defaults(run="kneesim.ros_tools.topic:main")


def _add_bag(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("bag", help="inspect, recover, replay and plot rosbag2 MCAP bags",
                                 description="Read, inspect, recover, replay and plot rosbag2 MCAP bags, "
                                 "finished or not.")
    sub = parser.add_subparsers(dest="bag_command", required=True, metavar="ACTION")
    inf = sub.add_parser("info", help="duration, topics, types, counts; says if the bag is truncated "
                         "(exit 1) or unreadable (exit 2)")
    inf.add_argument("bag", help="bag directory or .mcap file")
    inf.set_defaults(run="kneesim.ros_tools.bag:info_command")
    rec = sub.add_parser("recover", help="rewrite a truncated bag (recorder killed) with its summary and "
                         "metadata.yaml, as ros2 bag reindex does; the originals are kept as *.truncated")
    rec.add_argument("bag", help="bag directory")
    rec.set_defaults(run="kneesim.ros_tools.bag:recover_command")
    ply = sub.add_parser("play", help="republish a bag with its recorded timing")
    ply.add_argument("bag", help="bag directory or .mcap file")
    ply.add_argument("--rate", type=float, default=1.0, help="speed factor; 0 = as fast as possible")
    ply.add_argument("--as-fast-as-possible", action="store_true", help="same as --rate 0")
    ply.add_argument("--topics", nargs="+", help="only these topics")
    ply.add_argument("--clock", action="store_true",
                     help="publish /clock from the recorded receive times instead of replaying the bag's "
                     "/clock (for a sim-time graph leave it off: its /clock is replayed with the rest)")
    ply.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                     help="wait up to S seconds until every played topic has a subscriber")
    ply.add_argument("--delay", type=float, default=0.0, help="wait [s] before the first message")
    ply.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                     help="start S seconds after the bag's first message (latched topics start in "
                          "the state they were in then)")
    ply.add_argument("--playback-duration", type=float, metavar="S",
                     help="play only S seconds of bag time from the start point")
    ply.add_argument("--domain-id", type=int, help="ROS domain id (default: ROS_DOMAIN_ID)")
    ply.set_defaults(run="kneesim.ros_tools.bag_play:play_command")
    plot = sub.add_parser("plot", help="PNGs of a bag: knee angle over the gait cycle, features against "
                          "targets, impedance updates")
    plot.add_argument("bag", help="bag directory or .mcap file")
    plot.add_argument("--out", help="folder of the PNGs (default: out/bag_plot/<bag name>)")
    plot.add_argument("--task", default="treadmill",
                      help="task whose targets are drawn (treadmill, level_ground)")
    plot.set_defaults(run="kneesim.ros_tools.bag_plot:plot_command")


def _add_drl(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser("drl", help="deep-RL agents learning to walk with the prosthesis "
                                 "(train, eval, export, check; needs the drl extra)",
                                 description="Train the deep-RL agents and report them as the thesis does.")
    sub = parser.add_subparsers(dest="drl_command", required=True, metavar="ACTION")
    train = sub.add_parser(
        "train", help="train PPO+IL or PPO-CMA+IL",
        description="Train a deep-RL agent on the planar transfemoral walking environment "
        "(drl_agents/TransfemoralWalk-v0) with the thesis's imitation reward. Writes to --out: "
        "run.yaml, progress.csv (per iteration: episodes, return, duration, angle RMSE, actuator "
        "torques), checkpoints/ and the final model. --resume continues a run (stopped or "
        "finished) from its newest model.",
    )
    train.add_argument("--algo", choices=["ppo", "ppo-cma"],
                       help="ppo: PPO+IL (stable-baselines3); ppo-cma: PPO-CMA+IL (not with --resume)")
    train.add_argument("--steps", type=int, default=1_000_000,
                       help="environment steps (0.005 s each); with --resume the new total")
    train.add_argument("--resume", action="store_true",
                       help="go on training the run in --out from its newest model, with its own settings")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--out", default="out/drl/run", help="folder of the run")
    train.add_argument("--envs", type=int, default=1,
                       help="environments side by side, each in its own process when more than one")
    train.add_argument("--checkpoint-every", type=int, default=100_000, metavar="STEPS",
                       help="environment steps between checkpoints")
    train.add_argument("--env-config", default=None, help="environment YAML (default: the packaged one)")
    train.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    train.set_defaults(run="kneesim.cli.drl:train_command")
    ev = sub.add_parser(
        "eval", help="Tables V-VII and Figs. 4-6 of one or more runs, against a random policy",
        description="Evaluate trained runs (a run folder, or a checkpoint file in its checkpoints/) "
        "for --episodes episodes each from the same start states, print the thesis's Tables V "
        "(reward, duration), VI (angle difference to the reference per joint) and VII (actuator "
        "torque) with a random policy as the baseline, and write tables.md, evaluation.json and "
        "the three figures to --out.",
    )
    ev.add_argument("runs", nargs="+", help="run folders or checkpoint files")
    ev.add_argument("--episodes", type=int, default=50)
    ev.add_argument("--seed", type=int, default=1000, help="episode k starts from reset(seed=SEED + k)")
    ev.add_argument("--stochastic", action="store_true", help="sample actions instead of the policy's mean")
    ev.add_argument("--out", default=None, help="output folder (default: FIRST_RUN/eval)")
    ev.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ev.add_argument("--readme", default=None, metavar="PATH",
                    help="also rewrite the deep-RL block of this README (between its drl:begin and drl:end "
                    "markers) from the evaluation")
    ev.set_defaults(run="kneesim.cli.drl:eval_command")
    export = sub.add_parser(
        "export", help="copy a finished run's model without its training state (to share or commit)",
        description="Copy a finished run's settings, learning curve and final model to --out, the model "
        "without what only --resume needs (PPO-CMA's optimisers and history of past iterations): "
        "kneesim drl eval evaluates the copy with the same actions as the run.",
    )
    export.add_argument("source", metavar="RUN", help="a finished run folder (kneesim drl train --out)")
    export.add_argument("--out", required=True, help="folder of the copy")
    export.set_defaults(run="kneesim.cli.drl:export_command")
    check = sub.add_parser(
        "check", help="whether an evaluation still describes the environment and agents' code",
        description="Compare the code fingerprint that kneesim drl eval recorded in DIR/evaluation.json "
        "with the tree's (the shared core, the body model and drl_agents; not the PICE plant's person). "
        "Exit 0 when up to date, 1 when out of date or recorded without a fingerprint.",
    )
    check.add_argument("--out", default="docs/drl", metavar="DIR", help="folder of the evaluation")
    check.set_defaults(run="kneesim.cli.drl:check_command")


def _add_subjects(commands: argparse._SubParsersAction) -> None:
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
    sample.set_defaults(run="kneesim.cli.subjects:sample")


def _tuning_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--subject", default="AB1", help="AB1, AB2, TF1, TF2 or a subject YAML")
    parser.add_argument("--task", default="treadmill", choices=["treadmill", "level_ground"])
    parser.add_argument("--detector", default="reference", choices=CONTROLLERS,
                        help="phase source: ground-truth phases or the FSM's detector")
    parser.add_argument("--initial", default="random",
                        choices=["random", "default", "subject", "subject-random"],
                        help="random: feasible draw (seeded) around the FSM's default (the seed's "
                        "protocol); default: the controller's default; subject: the subject's own "
                        "target-free start (kneesim.sim.subject_start: scaled by body mass, walked, stance "
                        "adjusted); subject-random: feasible draw around the subject's start")
    _tuner_options(parser)
    parser.add_argument("--targets", default=None, help="targets YAML (default: packaged)")


def _tuner_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None, help="tuner YAML (instead of a preset)")
    parser.add_argument("--preset", default=None, choices=list(PRESETS),
                        help="packaged tuner preset: seed (the default, the seed's method) or "
                        "calibrated (the project's changes, config/tuner-calibrated.yaml)")


def _add_tuning(commands: argparse._SubParsersAction) -> None:
    tune = commands.add_parser(
        "tune", help="one PICE tuning trial: per-update lines, summary, policies, plots",
        description="Tune the twelve impedance parameters online with PICE from a random or "
        "pre-trained policy; print one line per impedance update, a summary, save the final "
        "policies (pice-policies/1 .npz) and the seed's Fig. 6-8 style plots. The summary says "
        "why the trial ended (success, cap, infeasible, fall, guard). Output files are named by the "
        "subject's name, also for a subject given as a path. Exit status: 0 success; 1 no success "
        "(cap, fall, guard); 2 bad input, or an initial impedance that is not safe for the subject "
        "(refused with the phase and the error measured).",
    )
    _tuning_options(tune)
    tune.add_argument("--policy", default="random", help="'random' or a policy file (.npz)")
    tune.add_argument("--seed", type=int, default=0, help="seed of plant, policies, initial")
    tune.add_argument("--max-updates", type=int, default=135, help="update cap (the seed: 135)")
    tune.add_argument("--out", default="out/tune", help="folder for policies, samples, plots")
    tune.set_defaults(run="kneesim.cli.tuning:tune")

    collect = commands.add_parser(
        "collect", help="trials under varied random behaviour policies; save the samples",
        description="Run tuning trials under a different random policy each and save all "
        "transition samples (x, u, g, x') in the pice-samples/1 .npz format.",
    )
    _tuning_options(collect)
    collect.add_argument("--trials", type=int, default=5)
    collect.add_argument("--updates", type=int, default=30, help="impedance updates per trial")
    collect.add_argument("--seed", type=int, default=100, help="seed of the first trial")
    collect.add_argument("--out", required=True, help="sample file (.npz)")
    collect.set_defaults(run="kneesim.cli.tuning:collect")

    train = commands.add_parser(
        "train-offline", help="offline PICE on a sample file; print the convergence per phase",
        description="Offline PICE (Algorithm 1) per phase on a pice-samples/1 file; prints "
        "||r_i - r_(i-1)|| per iteration and writes a pice-policies/1 file.",
    )
    train.add_argument("data", help="sample file written by kneesim collect")
    train.add_argument("-o", "--output", required=True, help="policy file (.npz)")
    _tuner_options(train)
    train.add_argument("--seed", type=int, default=0, help="exploration seed stored in the file")
    train.set_defaults(run="kneesim.cli.tuning:train_offline")


def _add_experiment(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "experiment", help="reproduce one of the seeds' experiments: report, CSV, figures",
        description="The PICE seed's experiments (Section V) and the DRL comparison, one command each "
        "(kneesim.experiments.suite). Writes report.md, trials.csv, series CSVs and PNGs.",
    )
    summaries = "; ".join(f"{name}: {summary}" for name, summary in SUMMARIES.items())
    parser.add_argument("name", choices=[*SUMMARIES, "all", "check"],
                        help=summaries + "; all: experiments 1-4 and subject-matrix, <out>/summary.json and "
                             "<out>.md; check: which results under --out no longer match the code")
    parser.add_argument("--trials", type=int, default=None, help="trials (default per experiment)")
    parser.add_argument("--workers", type=int, default=1, help="local worker processes")
    parser.add_argument("--out", default=None, help="output folder (default out/experiment/NAME)")
    parser.add_argument("--seed", type=int, default=0, help="experiment seed")
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="run trials as Ray tasks on this cluster, or 'local' to start one")
    parser.add_argument("--quick", action="store_true", help="tiny CI budget (numbers meaningless)")
    parser.add_argument("--targets", default=None, help="targets YAML (default: packaged)")
    parser.add_argument("--initial", default="random", choices=["random", "default"],
                        help="initial impedance: random feasible draws (the seed's) or the reference's "
                        "default (knee_fsm_ic.factory)")
    parser.add_argument("--readme", default=None, metavar="README",
                        help="with 'all': rewrite this file's results block from the summary")
    parser.add_argument("--stale-only", action="store_true",
                        help="with 'all': keep each published result that matches the tree's code "
                        "fingerprint and this run's settings, run only the missing and out-of-date ones")
    parser.add_argument("--subjects", default=None, metavar="DIR",
                        help="population: a folder of subject YAMLs (kneesim subjects sample) or one "
                        "subject; default the shipped subjects")
    parser.add_argument("--preset", default=None, choices=list(PRESETS),
                        help="tuner preset: the seed's method (seed, the default) or the project's changes "
                        "(calibrated); 'all' runs both side by side unless one is named")
    parser.set_defaults(run="kneesim.experiments.suite:run_command")
