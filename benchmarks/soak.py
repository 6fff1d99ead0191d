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
  start-up), the fitted slope [MiB/h], and the course: the RSS at the start and at each
  quarter of the run after that minute, with the slope of the last half (growth that levels
  off is the allocator's, growth that keeps its slope a leak);
- the watchdog trips ``fsm_ic`` reported (each one is 20 ms without a sample);
- every node's exit code after the ordered stop (0: it lived to the end and stopped cleanly)
  and its restarts.

With ``--attacks`` an attacker (its own rclpy context, as someone testing the graph would
attack it: ``tests/graph_peer.py``) injects the attacks of issue 24's table in rotation,
one every ``--attack-every-s``: torque commands for ``evil_joint`` from a second node, torque
commands with 2 efforts or none, torque commands from a second node that names itself
``fsm_ic`` (the right joint name), an impedance command with a NaN update index, a small
valid impedance change from a second node, a forged plant restart (sensor samples stamped
from t = 0.001 s) and a burst of joint states stamped far in the future. The torque attacks
answer every sample for ``--burst-s`` 1 ns after its stamp, each at a torque of its own
that fsm_ic never commands exactly. Then it also reports: the attacks injected per kind;
the samples whose applied torque (the plant's joint_state effort in the bag) equals either
rogue torque (goal 0); the attacker's messages the bag holds; the last /diagnostics of
``plant`` and ``fsm_ic`` (foreign publishers, refused and rejected messages); /knee/fault
counts per name (``fsm_ic/plant_restart``: goal 0); the impedance sets in force that came
from the attacker (goal 0). The forged sensor messages are told apart in the bag by their
content (knee at rest at FORGED_ANGLE_RAD, load FORGED_LOAD_N) and left out of the drops;
the attacker's torque commands likewise (wrong layout or a rogue torque). No node is
killed here: the fault tests cover kills, and a restart would change the memory figures.

Not a test and not run in CI: the issue asks for 30 minutes (the default).

Usage::

    python benchmarks/soak.py [--minutes 30] [--sample-s 10] [--keep-bag DIR] [--attacks]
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
from collections import Counter
from pathlib import Path

import numpy as np
from kneesim.ros_tools.bag import info, read_messages
from kneesim.ros_tools.launch import Supervisor, graph_commands, graph_env
from kneesim_core.codecs import CodecError, decode_impedance, decode_status

from kneesim_core import contract as c

sys.path.insert(0, str(Path(__file__).parents[1] / "tests"))  # the graph tests' attacker (graph_peer)
from graph_peer import IMPOSTOR_TORQUE_NM, ROGUE_TORQUE_NM, Peer, just_after, sample_pair, torque_command  # noqa: E402

WARMUP_S = 60.0  # memory growth is measured from here: start-up allocations are not growth
ATTACKER_NODE = "soak_attacker"
ROGUE_TORQUES = (ROGUE_TORQUE_NM, IMPOSTOR_TORQUE_NM)  # fsm_ic's torque is never exactly one of them
FORGED_ANGLE_RAD = 0.3  # the forged samples: knee at rest at this angle ...
FORGED_LOAD_N = 300.0  # ... under this axial load; the plant's are never exactly these
FUTURE_S = 1e5  # the far-future burst's first stamp [s]
FUTURE_BURST = 2000  # joint states per burst (fsm_ic's window holds 2000 at most)
RESTART_SAMPLES = 29  # forged sample pairs stamped 0.001 s, 0.002 s, ...: a plant restart
ATTACK_UPDATE_INDEX = 900_000  # the attacker's impedance updates count from here; the tuner's never get there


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
            # Growth that levels off (allocator arenas filling) tells itself from a leak by its course:
            # the RSS at each fifth of the run after the warm-up, and the slope of its last half.
            t_late, rss_late = t[late], rss[late]
            marks = np.linspace(t_late[0], t_late[-1], 5)
            course = [float(rss_late[np.searchsorted(t_late, m, side="right") - 1]) for m in marks]
            last = t_late >= marks[2]
            last_slope = np.polyfit(t_late[last], rss_late[last], 1)[0] * 3600.0 if last.sum() >= 2 \
                else float("nan")
            out[name] = {"start_mib": float(rss[late][0]), "end_mib": float(rss[-1]),
                         "growth_mib": float(rss[-1] - rss[late][0]), "slope_mib_per_h": float(slope),
                         "course_mib": course, "last_half_slope_mib_per_h": float(last_slope)}
        return out


def is_forged_sample(msg) -> bool:
    """True for a joint_state or pylon_wrench of the attacker's forged samples (see ``Attacker``)."""
    if hasattr(msg, "wrench"):
        return msg.wrench.force.z == FORGED_LOAD_N
    return len(msg.position) == 1 and msg.position[0] == FORGED_ANGLE_RAD and msg.velocity[0] == 0.0


def is_attacker_command(msg) -> bool:
    """True for a torque command of the attacker's: a wrong joint name or layout, or a rogue torque."""
    return list(msg.name) != [c.JOINT_NAME] or len(msg.effort) != 1 or float(msg.effort[0]) in ROGUE_TORQUES


def _ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def bag_figures(bag: Path) -> dict:
    """What the bag says, in one pass: the torque commands against the samples, the faults, the
    health last reported, and what of the attacker's got in.

    ``torque_commands``, matched by header stamp: ``unanswered``: samples (joint_state stamps)
    without a command of the same stamp; ``extra``: commands at no sample's stamp (watchdog
    damping commands); ``repeated``: commands beyond the first at one stamp.
    ``sensor_messages``: the plant's joint_state and pylon_wrench messages (forged ones left out);
    ``forged``: the attacker's per topic; ``rogue_torque_applied``: samples whose applied torque
    (joint_state effort) is a rogue torque; ``attacker_updates_in_force``: /knee/impedance sets
    whose update index is the attacker's (or not finite).
    """
    sample_ns: list[int] = []
    command_ns: list[int] = []
    sensors: Counter = Counter()
    forged: Counter = Counter()
    faults: Counter = Counter()
    health: dict[str, dict[str, str]] = {}
    rogue_applied = attacker_updates = 0
    topics = [c.JOINT_STATE.name, c.PYLON_WRENCH.name, c.TORQUE_COMMAND.name, c.FAULT.name, c.IMPEDANCE.name,
              c.DIAGNOSTICS.name]
    for topic, _, msg in read_messages(bag, topics):
        if topic in (c.JOINT_STATE.name, c.PYLON_WRENCH.name):
            if is_forged_sample(msg):
                forged[topic] += 1
                continue
            if topic == c.JOINT_STATE.name and len(msg.effort) != 1:
                forged[f"{topic} without one effort"] += 1  # not the plant's layout
                continue
            sensors[topic] += 1
            if topic == c.JOINT_STATE.name:
                sample_ns.append(_ns(msg))
                rogue_applied += min(abs(msg.effort[0] - tau) for tau in ROGUE_TORQUES) < 1e-9
        elif topic == c.TORQUE_COMMAND.name:
            if is_attacker_command(msg):
                forged[topic] += 1
            else:
                command_ns.append(_ns(msg))
        elif topic == c.IMPEDANCE.name:
            try:
                attacker_updates += decode_impedance(msg).index >= ATTACK_UPDATE_INDEX
            except CodecError:
                attacker_updates += 1  # a non-finite index: only the attacker sends one
        else:
            try:
                status = decode_status(msg)
            except CodecError:
                continue  # a node's own multi-status diagnostics: not one we read
            if topic == c.FAULT.name:
                faults[status.name] += 1
                if status.name == f"{c.FSM_NODE}/watchdog" and status.values.get("state") == "tripped":
                    faults[f"watchdog tripped by {status.values.get('detected_by', 'timer')}"] += 1
            elif status.name in (c.PLANT_NODE, c.FSM_NODE):
                health[status.name] = status.values
    samples = np.unique(np.array(sample_ns, dtype=np.int64))
    command_all = np.array(command_ns, dtype=np.int64)
    commands = np.unique(command_all)
    return {"torque_commands": {"unanswered": int(np.setdiff1d(samples, commands, assume_unique=True).size),
                                "extra": int(np.setdiff1d(commands, samples, assume_unique=True).size),
                                "repeated": int(command_all.size - commands.size)},
            "sensor_messages": dict(sensors), "forged": dict(forged), "faults": dict(faults), "health": health,
            "rogue_torque_applied": int(rogue_applied), "attacker_updates_in_force": int(attacker_updates)}


class Attacker(threading.Thread):
    """Issue 24's attacks on the running graph, one every ``every_s`` in the rotation of ``KINDS``.

    Its own rclpy context and node (``soak_attacker``), and, once the plant is stepping, a second
    node that names itself ``fsm_ic``. The torque attacks answer every sample for ``burst_s``,
    1 ns after its stamp (the newest command the real-time plant would apply).
    """

    KINDS = ("rogue_torque", "malformed_torque", "impostor_torque", "nan_update_index", "rogue_update",
             "forged_restart", "future_burst")

    def __init__(self, domain: int, every_s: float, burst_s: float) -> None:
        super().__init__(daemon=True)
        self.domain, self.every_s, self.burst_s = domain, every_s, burst_s
        self.injected: Counter = Counter()
        self.sent: Counter = Counter()  # messages sent, per attack kind
        self.stop = threading.Event()
        self.error = ""
        self._answer: tuple | None = None  # (kind, publisher, joint name, efforts to cycle through)
        self._answer_until = 0.0
        self._samples = 0

    def _on_sample(self, msg) -> None:
        if is_forged_sample(msg):
            return  # our own
        self._samples += 1
        if self._answer is None:
            return
        if time.monotonic() > self._answer_until:
            self._answer = None
            return
        kind, publisher, name, efforts = self._answer
        publisher.publish(torque_command(just_after(msg.header.stamp), name,
                                         efforts[self.sent[kind] % len(efforts)]))
        self.sent[kind] += 1

    def run(self) -> None:
        peer = Peer(self.domain, name=ATTACKER_NODE)
        impostor = None
        try:
            self.impedance = peer.listen(c.IMPEDANCE)  # latched, one message a change: the set in force
            peer.node.create_subscription(c.msg_type(c.JOINT_STATE.type), c.JOINT_STATE.name, self._on_sample,
                                          c.qos_profile(c.JOINT_STATE.qos))
            self.pub = {t.name: peer.publisher(t) for t in (c.TORQUE_COMMAND, c.IMPEDANCE_COMMAND,
                                                             c.JOINT_STATE, c.PYLON_WRENCH)}
            while not self.stop.is_set() and not (self._samples and self.impedance):
                peer.executor.spin_once(timeout_sec=0.05)
            # Joins a graph at work (an fsm_ic impostor at the start would be taken for the real one).
            impostor = Peer(self.domain, name=c.FSM_NODE)
            self.pub_impostor = impostor.publisher(c.TORQUE_COMMAND)
            next_at = time.monotonic() + self.every_s
            while not self.stop.is_set():
                peer.executor.spin_once(timeout_sec=0.01)
                if time.monotonic() >= next_at:
                    kind = self.KINDS[sum(self.injected.values()) % len(self.KINDS)]
                    getattr(self, f"_{kind}")()
                    self.injected[kind] += 1
                    next_at += self.every_s
        except Exception as error:  # noqa: BLE001 -- reported with the figures, not lost with the thread
            self.error = repr(error)
        finally:
            for p in (impostor, peer):
                if p is not None:
                    p.close()

    def _torques(self, kind: str, publisher, name: str, efforts: list[list[float]]) -> None:
        self._answer = (kind, publisher, name, efforts)
        self._answer_until = time.monotonic() + self.burst_s

    def _rogue_torque(self) -> None:
        self._torques("rogue_torque", self.pub[c.TORQUE_COMMAND.name], "evil_joint", [[ROGUE_TORQUE_NM]])

    def _malformed_torque(self) -> None:
        self._torques("malformed_torque", self.pub[c.TORQUE_COMMAND.name], c.JOINT_NAME,
                      [[ROGUE_TORQUE_NM, ROGUE_TORQUE_NM], []])

    def _impostor_torque(self) -> None:
        self._torques("impostor_torque", self.pub_impostor, c.JOINT_NAME, [[IMPOSTOR_TORQUE_NM]])

    def _update(self, kind: str, index: float, step: float) -> None:
        data = list(self.impedance[-1].data[:12])
        data[0] += step  # STF stiffness [Nm/deg], within the rate limit
        self.pub[c.IMPEDANCE_COMMAND.name].publish(
            c.msg_type(c.IMPEDANCE_COMMAND.type)(data=[*data, index]))
        self.sent[kind] += 1

    def _nan_update_index(self) -> None:
        self._update("nan_update_index", float("nan"), 0.0)  # 12 valid values: the set in force

    def _rogue_update(self) -> None:
        self._update("rogue_update", float(ATTACK_UPDATE_INDEX + self.injected["rogue_update"]), 0.1)

    def _forged_restart(self) -> None:
        for k in range(1, RESTART_SAMPLES + 1):
            joint, wrench = sample_pair(k * 1e-3, FORGED_ANGLE_RAD, FORGED_LOAD_N)
            self.pub[c.JOINT_STATE.name].publish(joint)
            self.pub[c.PYLON_WRENCH.name].publish(wrench)
        self.sent["forged_restart"] += 2 * RESTART_SAMPLES

    def _future_burst(self) -> None:
        for k in range(FUTURE_BURST):
            self.pub[c.JOINT_STATE.name].publish(sample_pair(FUTURE_S + k * 1e-3, FORGED_ANGLE_RAD,
                                                             FORGED_LOAD_N)[0])
        self.sent["future_burst"] += FUTURE_BURST


def nodes_on(domain: int, listen_s: float = 3.0) -> set[str]:
    """The names of the nodes already on ROS domain ``domain`` (after ``listen_s`` of discovery)."""
    probe = Peer(domain, name="soak_domain_probe")
    try:
        probe.spin_until(lambda: False, timeout=listen_s)
        return {name for name, _ in probe.node.get_node_names_and_namespaces()} - {"soak_domain_probe"}
    finally:
        probe.close()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="wall-clock minutes of real time")
    parser.add_argument("--sample-s", type=float, default=10.0, help="memory sampling period [s]")
    # Outside the graph tests' domains (1-100) and the other benchmarks' (80-99): a soak beside a test
    # run would otherwise record the other graph's faults.
    parser.add_argument("--domain-id", type=int, default=201 + os.getpid() % 31)
    parser.add_argument("--keep-bag", default="", help="copy the bag here (default: deleted)")
    parser.add_argument("--attacks", action="store_true", help="inject issue 24's attacks in rotation")
    parser.add_argument("--attack-every-s", type=float, default=3.0, help="one attack every this many s")
    parser.add_argument("--burst-s", type=float, default=0.3,
                        help="how long a torque attack answers the samples [s]")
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
    others = nodes_on(args.domain_id)
    if others:
        print(f"ROS domain {args.domain_id} is not private: nodes {sorted(others)} are on it; "
              f"choose another with --domain-id", file=sys.stderr)
        return 1
    load_at_start = os.getloadavg()
    sampler = MemorySampler(nodes, args.sample_s)
    sampler.start()
    attacker = Attacker(args.domain_id, args.attack_every_s, args.burst_s) if args.attacks else None
    if attacker is not None:
        attacker.start()
    supervisor = Supervisor(nodes, graph_env(args.domain_id))
    code = supervisor.run(finisher=c.PLANT_NODE)
    load_at_end = os.getloadavg()
    sampler.stop.set()
    if attacker is not None:
        attacker.stop.set()
        attacker.join(timeout=30)
    if not stats_path.exists():
        print(f"the graph failed (exit {code}) before the plant ran", file=sys.stderr)
        return 1
    stats = json.loads(stats_path.read_text())
    summary = info(bag)
    counts = {name: t.count for name, t in summary.topics.items()}
    figures = bag_figures(bag)
    faults = figures["faults"]
    trips = {kind: faults.get(f"watchdog tripped by {kind}", 0) for kind in ("timer", "sample")}
    coverage = figures["torque_commands"]
    sensors = figures["sensor_messages"]
    samples = stats["samples"]
    report = {
        "minutes": stats["wall_s"] / 60.0, "exit": code, "bag_complete": summary.complete,
        "domain_id": args.domain_id,
        # The machine's load from others as well: (1, 5, 15 min) load averages at the start and the end.
        "cores": os.cpu_count(), "load_average": {"start": load_at_start, "end": load_at_end},
        # After the ordered stop: 0 = the node lived to the end and stopped cleanly.
        "node_exit_codes": {n.name: n.process.returncode for n in nodes}, "restarts": supervisor.restarts,
        "plant": stats,
        # Per topic: samples the plant published minus messages (not forged ones) the bag holds.
        "dropped": {
            c.JOINT_STATE.name: samples - sensors.get(c.JOINT_STATE.name, 0),
            c.PYLON_WRENCH.name: samples - sensors.get(c.PYLON_WRENCH.name, 0),
            c.FSM_STATE.name: samples - counts.get(c.FSM_STATE.name, 0),
        },
        "torque_commands": coverage,
        "watchdog_trips": trips,
        "memory": sampler.growth(),
        "faults": faults,
        "health": figures["health"],
        "bag_counts": counts,
    }
    if attacker is not None:
        report["attacks"] = {
            "injected": dict(attacker.injected), "messages_sent": dict(attacker.sent),
            "attacker_error": attacker.error, "in_bag": figures["forged"],
            "rogue_torque_applied": figures["rogue_torque_applied"],
            "attacker_updates_in_force": figures["attacker_updates_in_force"],
            "plant_restarts_taken": faults.get(f"{c.FSM_NODE}/plant_restart", 0),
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
    start_load, end_load = ("/".join(f"{x:.2f}" for x in load) for load in (load_at_start, load_at_end))
    print(f"{report['cores']} cores, load average (1/5/15 min) {start_load} at the start, "
          f"{end_load} at the end; ROS domain {args.domain_id}, no other node on it at the start")
    print("dropped: " + ", ".join(f"{k} {v}" for k, v in report["dropped"].items()))
    print("torque commands: " + ", ".join(f"{k} {v}" for k, v in coverage.items()))
    print("node exit codes: " + ", ".join(f"{k} {v}" for k, v in report["node_exit_codes"].items())
          + "; restarts: " + ", ".join(f"{k} {v}" for k, v in supervisor.restarts.items()))
    for name, m in report["memory"].items():
        print(f"memory {name:20s} {m['start_mib']:7.1f} -> {m['end_mib']:7.1f} MiB "
              f"({m['growth_mib']:+.1f} MiB, {m['slope_mib_per_h']:+.1f} MiB/h; at each quarter "
              + " / ".join(f"{x:.1f}" for x in m["course_mib"])
              + f" MiB; last half {m['last_half_slope_mib_per_h']:+.1f} MiB/h)")
    if attacker is not None:
        attacks = report["attacks"]
        print("attacks injected (messages): " + ", ".join(
            f"{k} {v} ({attacks['messages_sent'].get(k, 0)})" for k, v in attacks["injected"].items())
              + (f"; attacker failed: {attacker.error}" if attacker.error else ""))
        print("attacker's messages in the bag: " + ", ".join(f"{k} {v}" for k, v in attacks["in_bag"].items()))
        print(f"rogue torques applied {attacks['rogue_torque_applied']}, attacker's impedance updates in force "
              f"{attacks['attacker_updates_in_force']}, plant restarts taken {attacks['plant_restarts_taken']}")
    for node, keys in ((c.PLANT_NODE, ("foreign_publishers", "foreign_commands_refused", "rejected_commands")),
                       (c.FSM_NODE, ("foreign_publishers", "foreign_messages_refused", "refused_updates",
                                     "future_halves_dropped"))):
        values = report["health"].get(node, {})
        print(f"{node} /diagnostics: " + ", ".join(f"{k} {values.get(k, '-')}" for k in keys))
    print("faults: " + ", ".join(f"{k} {v}" for k, v in sorted(faults.items())))
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
