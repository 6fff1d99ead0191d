"""Benchmark of the node graph over DDS: lockstep real-time factor and real-time loop quality.

Starts the graph with the same command lines as ``kneesim launch`` (every node
its own process, discovery on this host, a domain id of its own), lets the
plant run a fixed simulated time and reads the plant's loop statistics:

- lockstep: real-time factor (simulated / wall time) of the full graph at
  1 kHz (goal >= 1.5), and of the plant + fsm_ic pair alone; with
  ``--attribute`` also of the pair plus each listening node group (the
  recorder; impedance_update with the policy server), which tells what each
  costs the sample loop. Each lockstep RTF is also printed over the pair's of
  the same invocation, which the machine's drift moves far less;
- realtime: achieved loop rate, p50 / p99 / max sensor-to-command latency
  (plant publishes a sample -> its torque command is back) and missed
  deadlines (a command not back before the next 1 ms step) over
  ``--realtime-seconds`` (the issue asks for 5 minutes).

Usage::

    python benchmarks/graph_rtf.py [--lockstep-seconds 30] [--realtime-seconds 300] [--no-bag] [--attribute]
    python benchmarks/graph_rtf.py --variants [--repeat 2] [--lockstep-seconds 10] [--realtime-seconds 30]
    python benchmarks/graph_rtf.py --observers 0 1 3 [--observer-qos reliable best_effort] [--repeat 2]

``--variants`` compares the pair's set-ups (separate processes or ``kneesim launch
--compose``; the pair's ``gc`` parameter, default or freeze) in rounds, each
variant once a round: lockstep RTF of the pair alone and of the full graph, and
the realtime full graph's late commands (a command not back before the next
tick) as a fraction of the samples, each over the baseline's (separate, gc
default) of the same round.

``--observers N ...`` measures what outside readers cost the loop: the lockstep
full graph, separate and composed, with N rclpy subscriber processes on every
1 kHz topic (each with the contract's QoS, or best effort with ``--observer-qos``,
taking serialised messages as a bridge such as foxglove_bridge does), in rounds; RTF over the
same layout's with no observer in the same round, and the messages each observer got.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

from kneesim.ros_tools.launch import NODE_NAMES, Supervisor, graph_commands, graph_env

from kneesim_core import contract as c

# Node sets of the lockstep runs: name -> the nodes started besides the plant.
PAIR = (c.FSM_NODE,)
ALL = tuple(name for name in NODE_NAMES if name != c.PLANT_NODE)
ATTRIBUTION = {"pair+recorder": (c.FSM_NODE, c.RECORDER_NODE),
               "pair+update": (c.FSM_NODE, c.UPDATE_NODE, c.POLICY_NODE)}


def run_graph(mode: str, seconds: float, name: str, others: tuple[str, ...], record: bool, domain: int,
              out: Path, compose: bool = False, gc_mode: str | None = None) -> dict:
    """Run the plant and the nodes ``others`` for ``seconds`` of sim time; the plant's statistics.

    The recorder is left out when ``record`` is false. ``compose``: plant and fsm_ic in one
    process (``kneesim launch --compose``); ``gc_mode``: the pair's ``gc`` parameter (None: the
    YAML's).
    """
    args = argparse.Namespace(subject="AB1", task="treadmill", mode=mode, updates=0, seed=0, compose=compose)
    record = record and c.RECORDER_NODE in others
    commands = graph_commands(args, out / f"bag_{mode}_{name}" if record else None)
    commands = [n for n in commands if n.name == c.PLANT_NODE or n.name in others]
    stats = out / f"stats_{mode}_{name}.json"
    started = [n.name for n in commands if n.name != c.PLANT_NODE] + ([c.FSM_NODE] if compose else [])
    node = f"{c.PLANT_NODE}:" if compose else ""
    for n in commands:
        if n.name == c.PLANT_NODE:
            n.argv += ["-p", f"{node}duration_s:={seconds}", "-p", f"{node}stats_path:={stats}",
                       "-p", f"{node}wait_for_nodes:={','.join(started)}"]
            if gc_mode is not None and compose:
                n.argv += ["-p", f"{c.PLANT_NODE}:gc:={gc_mode}", "-p", f"{c.FSM_NODE}:gc:={gc_mode}"]
        if gc_mode is not None and not compose and n.name in (c.PLANT_NODE, c.FSM_NODE):
            n.argv += ["-p", f"gc:={gc_mode}"]
    code = Supervisor(commands, graph_env(domain)).run(finisher=c.PLANT_NODE)
    if not stats.exists():
        raise RuntimeError(f"{mode} {name} graph failed (exit {code}) before the plant ran")
    result = json.loads(stats.read_text())
    for windows in ("missed_windows", "overruns"):  # benchmarks/loop_profile.py's
        result.pop(windows, None)
    return {**result, "exit": code}


# --variants: the pair's process set-ups compared, interleaved, in one invocation: (compose, gc).
# The first is the baseline the lockstep RTFs are divided by.
BASELINE = "separate gc=default"
VARIANTS = {
    BASELINE: (False, "default"),
    "separate gc=freeze": (False, "freeze"),
    "composed gc=default": (True, "default"),
    "composed gc=freeze": (True, "freeze"),
}


def compare_variants(args: argparse.Namespace, out: Path) -> int:
    """Each variant in lockstep (the pair alone, the full graph) and in realtime (full graph),
    ``--repeat`` rounds interleaved; over the baseline's same run of the same round: lockstep RTF,
    realtime late-command fraction."""
    rows = []
    for round_ in range(args.repeat):
        for variant, (compose, gc_mode) in VARIANTS.items():
            for mode, graph, others, seconds in (("lockstep", "pair", PAIR, args.lockstep_seconds),
                                                 ("lockstep", "full", ALL, args.lockstep_seconds),
                                                 ("realtime", "full", ALL, args.realtime_seconds)):
                if seconds <= 0:
                    continue
                name = f"{graph}_{variant.replace(' ', '_').replace('=', '_')}_{round_}"
                try:
                    stats = run_graph(mode, seconds, name, others, not args.no_bag, args.domain_id, out,
                                      compose, gc_mode)
                except RuntimeError as error:
                    stats = {"error": str(error)}
                rows.append({"round": round_, "variant": variant, "mode": mode, "graph": graph,
                             "load": os.getloadavg()[0], **stats})
    print(f"{'round':>5s} {'variant':20s} {'run':14s} {'RTF':>6s} {'late %':>7s} {'/base':>6s} "
          f"{'p99 ms':>7s} {'max ms':>7s} {'timeouts':>8s} {'load':>5s}")
    for row in rows:
        run = f"{row['mode']} {row['graph']}"
        if "error" in row:
            print(f"{row['round']:5d} {row['variant']:20s} {run:14s} {row['error']}")
            continue
        base = next((r for r in rows if r["round"] == row["round"] and r["variant"] == BASELINE
                     and r["mode"] == row["mode"] and r["graph"] == row["graph"] and "rtf" in r), None)
        realtime = row["mode"] == "realtime"

        def late(r: dict) -> float:
            return 100.0 * r["missed_deadlines"] / max(r["samples"], 1) if r["mode"] == "realtime" else math.nan

        # lockstep: RTF over the baseline's; realtime: late fraction over the baseline's
        ratio = math.nan if base is None else late(row) / late(base) if realtime and late(base) > 0 \
            else math.nan if realtime else row["rtf"] / base["rtf"]
        print(f"{row['round']:5d} {row['variant']:20s} {run:14s} {row['rtf']:6.2f} {late(row):7.2f} "
              f"{ratio:6.2f} {row['latency_p99_ms']:7.3f} {row['latency_max_ms']:7.1f} "
              f"{row['command_timeouts']:8d} {row['load']:5.2f}")
    print(json.dumps(rows, indent=2))
    return 0


# An outside reader of the 1 kHz topics; prints how many messages it took when SIGINT ends it.
OBSERVER = textwrap.dedent("""
    import dataclasses, json, signal, sys, rclpy
    from rclpy.executors import ExternalShutdownException
    from kneesim_core import contract as c
    rclpy.init()
    node = rclpy.create_node("observer")
    got = [0]
    def count(msg):
        got[0] += 1
    # The contract's QoS, or best effort with it (argv[1]), as a viewer may ask for.
    def qos(t):
        return c.qos_profile(dataclasses.replace(t.qos, reliable=sys.argv[1] == "reliable"))
    # raw: serialised messages, as a bridge (foxglove_bridge, a recorder) takes them.
    subs = [node.create_subscription(c.msg_type(t.type), t.name, count, qos(t), raw=True)
            for t in c.TOPICS if t in (c.JOINT_STATE, c.PYLON_WRENCH, c.TORQUE_COMMAND, c.FSM_STATE)]
    print("ready", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    print(json.dumps(got[0]), flush=True)
""")


def compare_observers(args: argparse.Namespace, out: Path) -> int:
    """The lockstep full graph, separate and composed, with each count of outside observers."""
    rows = []
    env = graph_env(args.domain_id)
    for round_ in range(args.repeat):
        for compose in (False, True):
            for count, qos in [(n, q) for n in args.observers for q in (args.observer_qos if n else ["-"])]:
                observers = [subprocess.Popen([sys.executable, "-c", OBSERVER, qos], env=env, text=True,
                                              stdout=subprocess.PIPE) for _ in range(count)]
                for observer in observers:
                    observer.stdout.readline()  # "ready": subscribed before the plant's first sample
                layout = "composed" if compose else "separate"
                try:
                    stats = run_graph("lockstep", args.lockstep_seconds, f"obs{count}_{qos}_{layout}_{round_}",
                                      ALL, not args.no_bag, args.domain_id, out, compose)
                except RuntimeError as error:
                    stats = {"error": str(error)}
                for observer in observers:
                    observer.send_signal(signal.SIGINT)
                taken = [json.loads(observer.communicate(timeout=30)[0].split()[-1] or "0")
                         for observer in observers]
                rows.append({"round": round_, "layout": layout, "observers": count, "qos": qos, "taken": taken,
                             "load": os.getloadavg()[0], **stats})
    print(f"{'round':>5s} {'layout':9s} {'observers':>9s} {'qos':11s} {'RTF':>6s} {'/none':>6s} "
          f"{'timeouts':>8s} {'load':>5s}  messages taken per observer")
    for row in rows:
        if "error" in row:
            print(f"{row['round']:5d} {row['layout']:9s} {row['observers']:9d} {row['error']}")
            continue
        base = next((r for r in rows if r["round"] == row["round"] and r["layout"] == row["layout"]
                     and r["observers"] == 0 and "rtf" in r), None)
        ratio = row["rtf"] / base["rtf"] if base else math.nan
        print(f"{row['round']:5d} {row['layout']:9s} {row['observers']:9d} {row['qos']:11s} {row['rtf']:6.2f} "
              f"{ratio:6.2f} {row['command_timeouts']:8d} {row['load']:5.2f}  {row['taken']}")
    print(json.dumps(rows, indent=2))
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lockstep-seconds", type=float, default=30.0,
                        help="simulated seconds per lockstep run")
    parser.add_argument("--realtime-seconds", type=float, default=300.0, help="seconds of the realtime run")
    parser.add_argument("--no-bag", action="store_true", help="do not start the recorder")
    parser.add_argument("--attribute", action="store_true",
                        help="lockstep also with the pair plus each listening node group alone")
    parser.add_argument("--variants", action="store_true",
                        help="compare the pair's set-ups (separate processes, composed, composed with "
                        "gc.freeze), interleaved")
    parser.add_argument("--observers", type=int, nargs="+", metavar="N",
                        help="lockstep full graph with N outside subscribers on the 1 kHz topics, each N")
    parser.add_argument("--observer-qos", nargs="+", default=["reliable"], choices=["reliable", "best_effort"],
                        help="--observers: the observers' reliability, each in turn (history: the contract's)")
    parser.add_argument("--repeat", type=int, default=2, help="--variants, --observers: rounds")
    parser.add_argument("--domain-id", type=int, default=90 + os.getpid() % 10)
    args = parser.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        if args.variants:
            return compare_variants(args, out)
        if args.observers:
            return compare_observers(args, out)
        runs = [("lockstep", "pair", PAIR, args.lockstep_seconds)]
        if args.attribute:
            runs += [("lockstep", name, others, args.lockstep_seconds) for name, others in ATTRIBUTION.items()]
        runs += [("lockstep", "full", ALL, args.lockstep_seconds),
                 ("realtime", "full", ALL, args.realtime_seconds)]
        for mode, name, others, seconds in runs:
            if seconds <= 0:
                continue
            stats = run_graph(mode, seconds, name, others, not args.no_bag, args.domain_id, out)
            results[f"{mode}_{name}"] = stats
    # The machine's speed drifts between runs (a shared 2-core VM: the pair ran at 1.5-2.0x on
    # one day); a lockstep run's RTF over the pair's in the same invocation drifts far less.
    pair_rtf = results["lockstep_pair"]["rtf"] if "lockstep_pair" in results else math.nan
    print(f"{'run':22s} {'sim s':>7s} {'RTF':>6s} {'/pair':>6s} {'rate Hz':>8s} {'p50 ms':>7s} {'p99 ms':>7s} "
          f"{'max ms':>7s} {'missed':>7s} {'timeouts':>8s}")
    for name, s in results.items():
        ratio = s["rtf"] / pair_rtf if name.startswith("lockstep") else math.nan
        print(f"{name:22s} {s['sim_s']:7.1f} {s['rtf']:6.2f} {ratio:6.2f} {s['rate_hz']:8.1f} "
              f"{s['latency_p50_ms']:7.3f} {s['latency_p99_ms']:7.3f} {s['latency_max_ms']:7.2f} "
              f"{s['missed_deadlines']:7d} {s['command_timeouts']:8d}")
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
