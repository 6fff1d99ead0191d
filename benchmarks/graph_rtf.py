"""Benchmark of the node graph over DDS: lockstep real-time factor and real-time loop quality.

Starts the graph with the same command lines as ``kneesim launch`` (every node
its own process, discovery on this host, a domain id of its own), lets the
plant run a fixed simulated time and reads the plant's loop statistics:

- lockstep: real-time factor (simulated / wall time) of the full graph at
  1 kHz (goal >= 1.5), and of the plant + fsm_ic pair alone;
- realtime: achieved loop rate, p50 / p99 / max sensor-to-command latency
  (plant publishes a sample -> its torque command is back) and missed
  deadlines (a command not back before the next 1 ms step) over
  ``--realtime-seconds`` (the issue asks for 5 minutes).

Usage::

    python benchmarks/graph_rtf.py [--lockstep-seconds 30] [--realtime-seconds 300] [--no-bag]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from kneesim.launch import Supervisor, graph_commands, graph_env

from gait_sim import contract as c


def run_graph(mode: str, seconds: float, nodes: str, record: bool, domain: int, out: Path) -> dict:
    """Run the graph (``nodes``: "full" or "pair") for ``seconds`` of sim time; the plant's statistics."""
    args = argparse.Namespace(subject="AB1", task="treadmill", mode=mode, updates=0, seed=0)
    bag = out / f"bag_{mode}_{nodes}" if record and nodes == "full" else None
    commands = graph_commands(args, bag)
    if nodes == "pair":
        commands = [n for n in commands if n.name in (c.PLANT_NODE, c.FSM_NODE)]
    stats = out / f"stats_{mode}_{nodes}.json"
    for n in commands:
        if n.name == c.PLANT_NODE:
            n.argv += ["-p", f"duration_s:={seconds}", "-p", f"stats_path:={stats}"]
            if nodes == "pair":
                n.argv += ["-p", f"wait_for_nodes:={c.FSM_NODE}"]
    code = Supervisor(commands, graph_env(domain)).run(finisher=c.PLANT_NODE)
    if not stats.exists():
        raise RuntimeError(f"{mode} {nodes} graph failed (exit {code}) before the plant ran")
    return {**json.loads(stats.read_text()), "exit": code}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lockstep-seconds", type=float, default=30.0,
                        help="simulated seconds per lockstep run")
    parser.add_argument("--realtime-seconds", type=float, default=300.0, help="seconds of the realtime run")
    parser.add_argument("--no-bag", action="store_true", help="do not start the recorder")
    parser.add_argument("--domain-id", type=int, default=90 + os.getpid() % 10)
    args = parser.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        for mode, nodes, seconds in (("lockstep", "pair", args.lockstep_seconds),
                                     ("lockstep", "full", args.lockstep_seconds),
                                     ("realtime", "full", args.realtime_seconds)):
            if seconds <= 0:
                continue
            stats = run_graph(mode, seconds, nodes, not args.no_bag, args.domain_id, out)
            results[f"{mode}_{nodes}"] = stats
    print(f"{'run':18s} {'sim s':>7s} {'RTF':>6s} {'rate Hz':>8s} {'p50 ms':>7s} {'p99 ms':>7s} "
          f"{'max ms':>7s} {'missed':>7s} {'timeouts':>8s}")
    for name, s in results.items():
        print(f"{name:18s} {s['sim_s']:7.1f} {s['rtf']:6.2f} {s['rate_hz']:8.1f} {s['latency_p50_ms']:7.3f} "
              f"{s['latency_p99_ms']:7.3f} {s['latency_max_ms']:7.2f} {s['missed_deadlines']:7d} "
              f"{s['command_timeouts']:8d}")
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
