"""Soak benchmark of the node graph (issue 8, test 5): real time at 1 kHz with the recorder, for a long time.

Starts the whole graph with the command lines of ``kneesim launch --mode
realtime`` (every node its own process; the recorder on), lets the plant run
``--minutes`` of wall-clock time and reports:

- dropped messages: per per-sample topic, the messages the bag holds against
  the samples the plant published (goal 0); for torque commands, by stamp:
  samples in the bag without a command of their stamp, and commands at no
  sample's stamp (the damping command a watchdog trip on a silence sends,
  stamped 1 ns after the last sample; a trip seen when a late sample arrives
  sends none);
- missed control deadlines (a command not back before the next 1 ms step),
  command timeouts, late commands, the loop rate and p50 / p99 / max
  sensor-to-command latency, and how long after its scheduled tick a sample
  is published (publishing, plus the step when the answer came too late to
  step ahead: the controller has the rest of the period), from the plant's
  statistics;
- memory: resident set size of every node process, sampled every
  ``--sample-s``; growth = last sample - the sample one minute in (after
  start-up), and the fitted slope [MiB/h];
- the watchdog trips ``fsm_ic`` reported (each one is 20 ms without a sample).

Not a test and not run in CI: the issue asks for 30 minutes (the default).

Usage::

    python benchmarks/soak.py [--minutes 30] [--sample-s 10] [--keep-bag DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from kneesim.ros_tools.bag import info, read_messages
from kneesim.ros_tools.launch import Supervisor, graph_commands, graph_env
from kneesim_core.codecs import decode_status

from kneesim_core import contract as c

WARMUP_S = 60.0  # memory growth is measured from here: start-up allocations are not growth


def rss_mib(pid: int) -> float:
    """Resident set size [MiB] of ``pid`` (nan once it has ended)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        pass
    return float("nan")


class MemorySampler(threading.Thread):
    """Samples the RSS of every started node every ``period_s`` until stopped."""

    def __init__(self, nodes, period_s: float) -> None:
        super().__init__(daemon=True)
        self.nodes, self.period_s = nodes, period_s
        self.samples: dict[str, list[tuple[float, float]]] = {n.name: [] for n in nodes}
        self.stop = threading.Event()
        self.t0 = time.monotonic()

    def run(self) -> None:
        while not self.stop.wait(self.period_s):
            now = time.monotonic() - self.t0
            for n in self.nodes:
                if n.process is not None and n.process.poll() is None:
                    self.samples[n.name].append((now, rss_mib(n.process.pid)))

    def growth(self) -> dict[str, dict[str, float]]:
        out = {}
        for name, samples in self.samples.items():
            if len(samples) < 3:
                continue
            t, rss = np.array(samples).T
            late = t >= min(WARMUP_S, t[-1] / 2)
            slope = np.polyfit(t[late], rss[late], 1)[0] * 3600.0 if late.sum() >= 2 else float("nan")
            out[name] = {"start_mib": float(rss[late][0]), "end_mib": float(rss[-1]),
                         "growth_mib": float(rss[-1] - rss[late][0]), "slope_mib_per_h": float(slope)}
        return out


def command_coverage(bag: Path) -> dict[str, int]:
    """Torque commands against samples, matched by header stamp, from the bag.

    ``unanswered``: samples (joint_state stamps) without a command of the same stamp;
    ``extra``: commands at no sample's stamp (watchdog damping commands);
    ``repeated``: commands beyond the first at one stamp.
    """
    stamps: dict[str, list[int]] = {c.JOINT_STATE.name: [], c.TORQUE_COMMAND.name: []}
    for topic, _, msg in read_messages(bag, list(stamps)):
        stamps[topic].append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
    sample_ns = np.unique(np.array(stamps[c.JOINT_STATE.name], dtype=np.int64))
    command_all = np.array(stamps[c.TORQUE_COMMAND.name], dtype=np.int64)
    command_ns = np.unique(command_all)
    return {"unanswered": int(np.setdiff1d(sample_ns, command_ns, assume_unique=True).size),
            "extra": int(np.setdiff1d(command_ns, sample_ns, assume_unique=True).size),
            "repeated": int(command_all.size - command_ns.size)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="wall-clock minutes of real time")
    parser.add_argument("--sample-s", type=float, default=10.0, help="memory sampling period [s]")
    parser.add_argument("--domain-id", type=int, default=80 + os.getpid() % 10)
    parser.add_argument("--keep-bag", default="", help="copy the bag here (default: deleted)")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="soak_"))
    bag = folder / "bag"
    stats_path = folder / "plant_stats.json"
    launch_args = argparse.Namespace(subject="AB1", task="treadmill", mode="realtime", updates=0, seed=0)
    nodes = graph_commands(launch_args, bag)
    for n in nodes:
        if n.name == c.PLANT_NODE:
            n.argv += ["-p", f"duration_s:={args.minutes * 60.0}", "-p", f"stats_path:={stats_path}",
                       "-p", "stop_on_fall:=false"]
        elif n.name == c.UPDATE_NODE:
            # The soak outlasts a tuning trial: no cap, and the node stays up after a success.
            n.argv += ["-p", "max_updates:=100000", "-p", "exit_at_trial_end:=false"]
    sampler = MemorySampler(nodes, args.sample_s)
    sampler.start()
    code = Supervisor(nodes, graph_env(args.domain_id)).run(finisher=c.PLANT_NODE)
    sampler.stop.set()
    if not stats_path.exists():
        print(f"the graph failed (exit {code}) before the plant ran", file=sys.stderr)
        return 1
    stats = json.loads(stats_path.read_text())
    summary = info(bag)
    counts = {name: t.count for name, t in summary.topics.items()}
    trips = {"timer": 0, "sample": 0}
    for _, _, msg in read_messages(bag, [c.FAULT.name]):
        status = decode_status(msg)
        values = status.values
        if status.name == f"{c.FSM_NODE}/watchdog" and values.get("state") == "tripped":
            trips[values.get("detected_by", "timer")] += 1
    coverage = command_coverage(bag)
    samples = stats["samples"]
    report = {
        "minutes": stats["wall_s"] / 60.0, "exit": code, "bag_complete": summary.complete,
        "plant": stats,
        # Per topic: samples the plant published minus messages the bag holds.
        "dropped": {
            c.JOINT_STATE.name: samples - counts.get(c.JOINT_STATE.name, 0),
            c.PYLON_WRENCH.name: samples - counts.get(c.PYLON_WRENCH.name, 0),
            c.FSM_STATE.name: samples - counts.get(c.FSM_STATE.name, 0),
        },
        "torque_commands": coverage,
        "watchdog_trips": trips,
        "memory": sampler.growth(),
        "bag_counts": counts,
    }
    if args.keep_bag:
        shutil.copytree(bag, Path(args.keep_bag) / bag.name, dirs_exist_ok=True)
    shutil.rmtree(folder, ignore_errors=True)
    missed = stats["missed_deadlines"]
    print(f"soak {stats['wall_s'] / 60.0:.2f} min realtime: {samples} samples, rate {stats['rate_hz']:.1f} Hz, "
          f"missed deadlines {missed} ({100.0 * missed / max(samples, 1):.2f} %), "
          f"latency p50 {stats['latency_p50_ms']:.3f} / p99 {stats['latency_p99_ms']:.3f} / max "
          f"{stats['latency_max_ms']:.2f} ms, sample published p50 {stats['publish_offset_p50_ms']:.3f} / "
          f"p99 {stats['publish_offset_p99_ms']:.3f} ms after its tick, "
          f"watchdog trips {trips['timer']} on a silence, "
          f"{trips['sample']} on a late sample")
    print("dropped: " + ", ".join(f"{k} {v}" for k, v in report["dropped"].items()))
    print("torque commands: " + ", ".join(f"{k} {v}" for k, v in coverage.items()))
    for name, m in report["memory"].items():
        print(f"memory {name:20s} {m['start_mib']:7.1f} -> {m['end_mib']:7.1f} MiB "
              f"({m['growth_mib']:+.1f} MiB, {m['slope_mib_per_h']:+.1f} MiB/h)")
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
