"""Where the 1 kHz loop's time goes: py-spy on the running plant and fsm_ic processes, GC pauses.

Starts the graph with ``kneesim launch``'s command lines (the plant + fsm_ic
pair, or the full graph with ``--full``), in lockstep or realtime, for
``--seconds`` of sim time, and samples the plant's and fsm_ic's Python stacks
with py-spy (``record --idle --nonblocking``: the process is not paused, and
waiting is counted). Each process's samples are split into what the loop is
doing (inclusive, by the first frame of the stack that names one of
``CATEGORIES``): waiting in the wait set, the guarded take (ctypes
``rcl_take_serialized_message`` and its GID check), reading and writing the
CDR templates, publishing, the physics step, the controller, the executor's
service turns. A ``sitecustomize`` put on the nodes' ``PYTHONPATH`` times every
garbage collection (through ``gc.callbacks``), every executor turn and every
publish longer than 0.1 ms; the collections during the plant's loop are
printed per process and generation (count, total, longest pause), and in
realtime the plant's missed deadlines are set beside them: which share of the
late commands' periods each kind of event overlaps, against the share of all
periods it overlaps (chance).

Needs py-spy (the bench extra) and ptrace rights on the node processes, unless ``--no-py-spy``.

Usage::

    python benchmarks/loop_profile.py [--mode lockstep|realtime] [--seconds 20] [--full | --recorder]
        [--rate 500] [--compose] [--gc default|freeze] [--no-py-spy]
"""

from __future__ import annotations

import argparse
import bisect
import collections
import contextlib
import json
import linecache
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from kneesim.ros_tools.launch import NODE_NAMES, Supervisor, graph_commands, graph_env

from kneesim_core import contract as c

# What a sample of the loop is doing, by the innermost frame that says it: (category, function,
# file ending, source-line text or ""). Matched from the leaf up; a stack under the start-up
# (imports, node construction, waiting for the graph) is not the loop's and is left out.
CATEGORIES = (
    ("guarded take (ctypes rcl_take_serialized_message, GID check)", "take", "node_support.py", ""),
    ("guarded take (ctypes rcl_take_serialized_message, GID check)", "accepts", "node_support.py", ""),
    ("plain take (rclpy)", "spin_once", "node_support.py", "take_message("),
    ("CDR template read", "unpack", "node_support.py", ""),
    ("CDR template write", "pack", "node_support.py", ""),
    ("publish (rclpy)", "publish", "rclpy/publisher.py", ""),
    ("physics step", "step", "gait_sim/plant.py", ""),
    ("controller step", "step", "knee_fsm_ic/controller.py", ""),
    ("executor service turn (rclpy)", "", "rclpy/executors.py", ""),
    ("wait (rcl wait set)", "spin_once", "node_support.py", "wait_set.wait("),
)
STARTUP = ("_find_and_load", "_wait_for_graph", "__init__ (", "declare (", "run_node (/", "<module> (/")
OTHER = "node code (plant_node / fsm_node, Python glue)"


def _frame(text: str) -> tuple[str, str, int]:
    """(function, file, line) of one py-spy frame ``function (file:line)``."""
    function, _, where = text.partition(" (")
    path, _, line = where.rstrip(")").rpartition(":")
    return function, path, int(line) if line.isdigit() else 0


def categorise(stack: str) -> str | None:
    """The category of one collapsed py-spy stack (frames root;...;leaf); None for start-up."""
    frames = stack.split(";")
    leaf_module = frames[-1]
    if any(marker in frame for frame in frames for marker in STARTUP[:4]) or \
            (len(frames) <= 2 and leaf_module.startswith("<module>")):
        return None
    for text in reversed(frames):
        function, path, line = _frame(text)
        source = linecache.getline(path, line) if line else ""
        for name, wanted, ending, snippet in CATEGORIES:
            if (not wanted or function == wanted) and path.endswith(ending) and snippet in source:
                return name
    return OTHER


def summarise(raw: Path) -> dict[str, float]:
    """Share of the loop's samples per category, from py-spy's raw (collapsed) output."""
    counts: collections.Counter = collections.Counter()
    for line in raw.read_text().splitlines():
        stack, _, n = line.rpartition(" ")
        category = categorise(stack) if stack else None
        if category is not None:
            counts[category] += int(n)
    total = sum(counts.values()) or 1
    return {name: n / total for name, n in counts.most_common()}


# Put on the nodes' PYTHONPATH: times every collection, every turn of an rclpy executor and every
# publish that takes longer than SLOW_PUBLISH_S, as (start, end) on time.perf_counter (the monotonic
# clock every process shares, as the plant's missed-deadline windows are); at exit writes them to
# $LOOP_PROFILE_GC/<script>.json with the offset of time.time() from that clock.
SLOW_PUBLISH_S = 1e-4
EVENT_TIMER = f'''
import atexit, gc, json, os, sys, time
_events = {{"gc": [], "executor": [], "publish": []}}
_started = [0.0]
def _gc_timer(phase, info):
    if phase == "start":
        _started[0] = time.perf_counter()
    else:
        _events["gc"].append((_started[0], time.perf_counter(), info["generation"]))
gc.callbacks.append(_gc_timer)
try:
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.publisher import Publisher
    _spin_once, _publish = SingleThreadedExecutor.spin_once, Publisher.publish
    def _timed_spin_once(self, *args, **kwargs):
        start = time.perf_counter()
        try:
            return _spin_once(self, *args, **kwargs)
        finally:
            _events["executor"].append((start, time.perf_counter()))
    def _timed_publish(self, msg):
        start = time.perf_counter()
        _publish(self, msg)
        end = time.perf_counter()
        if end - start > {SLOW_PUBLISH_S!r}:
            _events["publish"].append((start, end))
    SingleThreadedExecutor.spin_once, Publisher.publish = _timed_spin_once, _timed_publish
except ImportError:  # not a node
    pass
def _write():
    name = os.path.basename(sys.argv[0])
    with open(os.path.join(os.environ["LOOP_PROFILE_GC"], name + ".json"), "w") as out:
        json.dump({{**_events, "offset": time.time() - time.perf_counter()}}, out)
atexit.register(_write)
'''


def gc_in_loop(pauses: list, start: float, end: float) -> str:
    """Collections begun between ``start`` and ``end`` [s, perf_counter]: count, total, longest pause
    per generation."""
    pauses = [(g, e - s) for s, e, g in pauses if start <= s <= end]
    parts = []
    for generation in (0, 1, 2):
        mine = [p for g, p in pauses if g == generation]
        if mine:
            parts.append(f"gen{generation}: {len(mine)} x, {sum(mine) * 1e3:.1f} ms in all, longest "
                         f"{max(mine) * 1e3:.2f} ms")
    return "; ".join(parts) or "no collection"


def attribute_late(windows: list, events: dict[str, dict], samples: int, period: float, start: float,
                   end: float) -> None:
    """Print what the periods of the late commands coincide with, against how often it happens at all.

    ``windows``: the plant's missed deadlines (tick, sample published, deadline) [s]; ``events``:
    per process the intervals of its collections, executor turns and slow publishes. A late command
    coincides with an event that overlaps its period (tick to deadline); ``chance`` is the share of
    all periods of the loop that such events overlap, which the share among late periods is to be
    read against. The last rows are exclusive, in that order: the first cause that fits each.
    """
    wall = max(end - start, period)
    causes = {}
    for process, kinds in events.items():
        for kind in ("gc", "executor", "publish"):
            intervals = [(s, e) for s, e, *_ in kinds.get(kind, ()) if start <= s <= end]
            causes[f"{kind} in {process}"] = intervals
    share = 100 * len(windows) / max(samples, 1)
    print(f"\nlate commands: {len(windows)} of {samples} samples ({share:.2f} %); "
          "what their periods coincide with:")
    print(f"  {'event':36s} {'late %':>7s} {'chance %':>9s}")
    hits = {}
    for name, intervals in causes.items():
        intervals.sort()
        starts = [s for s, _ in intervals]
        hit = set()
        for k, (tick, _, deadline) in enumerate(windows):
            # One process's intervals of one kind do not overlap: the one begun before the tick
            # overlaps if it ends after it, and any begun in the period does.
            j = bisect.bisect_left(starts, tick)
            if (j > 0 and intervals[j - 1][1] >= tick) or (j < len(starts) and starts[j] < deadline):
                hit.add(k)
        hits[name] = hit
        chance = min(1.0, sum(e - s + period for s, e in intervals) / wall)
        print(f"  {name:36s} {100 * len(hit) / max(len(windows), 1):7.1f} {100 * chance:9.1f}")
    late_publish = {k for k, (tick, published, _) in enumerate(windows) if published - tick > period / 2}
    print(f"  {'sample published > half a period late':36s} "
          f"{100 * len(late_publish) / max(len(windows), 1):7.1f}")
    left = set(range(len(windows)))
    print("  exclusive, first that fits:")
    for name, hit in [*sorted(hits.items(), key=lambda item: not item[0].startswith("gc")),
                      ("sample published late", late_publish)]:
        mine = left & hit
        left -= mine
        print(f"    {name:34s} {100 * len(mine) / max(len(windows), 1):7.1f}")
    print(f"    {'none of these (scheduling, transport)':34s} {100 * len(left) / max(len(windows), 1):7.1f}")


def attribute_lost(overruns: list, plant_events: dict, period: float, start: float, end: float) -> None:
    """Print the ticks the plant skipped (lost samples: it overran a whole period and did not catch
    up) and which share of those stalls it spent collecting garbage, in executor turns, publishing.

    ``overruns``: (missed tick, resumed) [s]; ``plant_events``: the plant process's timed intervals.
    """
    stalled = sum(resumed - tick for tick, resumed in overruns)
    wall = max(end - start, period)
    print(f"\nlost samples: {len(overruns)} overruns, {stalled / period:.0f} ticks skipped "
          f"({100 * stalled / wall:.1f} % of the loop's wall time); of that time the plant spent")
    for kind in ("gc", "executor", "publish"):
        intervals = [(s, e) for s, e, *_ in plant_events.get(kind, ()) if start <= s <= end]
        inside = sum(max(0.0, min(e, resumed) - max(s, tick)) for tick, resumed in overruns
                     for s, e in intervals if s < resumed and e > tick)
        longest = max((e - s for s, e in intervals), default=0.0)
        print(f"  {100 * inside / max(stalled, 1e-12):6.1f} % in {kind} (longest {longest * 1e3:.2f} ms)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", default="lockstep", choices=["lockstep", "realtime"])
    parser.add_argument("--seconds", type=float, default=20.0, help="sim seconds the plant runs")
    parser.add_argument("--full", action="store_true", help="the full graph (recorder, tuner), not the pair")
    parser.add_argument("--recorder", action="store_true", help="the pair and the recorder")
    parser.add_argument("--compose", action="store_true",
                        help="the pair in one process (kneesim launch --compose)")
    parser.add_argument("--gc", default=None, choices=["default", "freeze"],
                        help="the pair's gc parameter (default: the nodes' YAML, freeze)")
    parser.add_argument("--rate", type=int, default=500, help="py-spy samples per second")
    parser.add_argument("--keep", default="", help="copy py-spy's raw stacks into this folder")
    parser.add_argument("--nice", type=int, default=0,
                        help="run every thread of the plant and fsm_ic at this nice value (< 0 needs root)")
    parser.add_argument("--no-py-spy", action="store_true",
                        help="time collections, executor turns and publishes only (py-spy's own load aside)")
    parser.add_argument("--domain-id", type=int, default=70 + os.getpid() % 10)
    args = parser.parse_args()
    py_spy = shutil.which("py-spy", path=str(Path(sys.executable).parent)) or shutil.which("py-spy")
    if py_spy is None and not args.no_py_spy:
        print("py-spy not found: pip install -e '.[bench]'", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        (out / "site").mkdir()
        (out / "site/sitecustomize.py").write_text(EVENT_TIMER)
        launch_args = argparse.Namespace(subject="AB1", task="treadmill", mode=args.mode, updates=0, seed=0,
                                         compose=args.compose)
        commands = graph_commands(launch_args, out / "bag" if args.full or args.recorder else None)
        keep = set(NODE_NAMES) if args.full else {c.PLANT_NODE, c.FSM_NODE} | (
            {c.RECORDER_NODE} if args.recorder else set())
        commands = [n for n in commands if n.name in keep]
        stats = out / "stats.json"
        others = [n.name for n in commands if n.name != c.PLANT_NODE] + ([c.FSM_NODE] if args.compose else [])
        node = f"{c.PLANT_NODE}:" if args.compose else ""
        for n in commands:
            if n.name == c.PLANT_NODE:
                n.argv += ["-p", f"{node}duration_s:={args.seconds}", "-p", f"{node}stats_path:={stats}",
                           "-p", f"{node}wait_for_nodes:={','.join(others)}"]
            if args.gc is not None and n.name in (c.PLANT_NODE, c.FSM_NODE):
                prefixes = (f"{c.PLANT_NODE}:", f"{c.FSM_NODE}:") if args.compose else ("",)
                n.argv += [arg for prefix in prefixes for arg in ("-p", f"{prefix}gc:={args.gc}")]
        env = graph_env(args.domain_id)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(out / "site"), env.get("PYTHONPATH")]))
        env["LOOP_PROFILE_GC"] = str(out)
        supervisor = Supervisor(commands, env)
        profiled = [] if args.no_py_spy else [n for n in commands if n.name in (c.PLANT_NODE, c.FSM_NODE)]
        spies: dict[str, subprocess.Popen] = {}

        def attach() -> None:
            for n in profiled:
                while n.process is None:
                    time.sleep(0.01)
                spies[n.name] = subprocess.Popen(
                    [py_spy, "record", "--pid", str(n.process.pid), "--idle", "--nonblocking",
                     "--full-filenames", "--rate", str(args.rate), "--format", "raw",
                     "--output", str(out / f"{n.name}.txt")],
                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

        attacher = threading.Thread(target=attach)
        attacher.start()
        running = threading.Event()
        running.set()

        def renice() -> None:
            """Every thread of the pair's processes (DDS starts its own) at ``--nice``, new ones too."""
            pair = [n for n in commands if n.name in (c.PLANT_NODE, c.FSM_NODE)]
            while running.is_set():
                for n in pair:
                    if n.process is not None:
                        for task in Path(f"/proc/{n.process.pid}/task").glob("*"):
                            with contextlib.suppress(OSError):
                                os.setpriority(os.PRIO_PROCESS, int(task.name), args.nice)
                time.sleep(0.5)

        renicer = threading.Thread(target=renice, daemon=True)
        if args.nice:
            renicer.start()
        code = supervisor.run(finisher=c.PLANT_NODE)
        running.clear()
        attacher.join()
        for spy in spies.values():
            spy.wait(timeout=60)
        if not stats.exists():
            print(f"the graph failed (exit {code}) before the plant ran", file=sys.stderr)
            return 1
        loop = json.loads(stats.read_text())
        graph = "full graph" if args.full else "pair + recorder" if args.recorder else "pair"
        print(f"{args.mode}{' composed' if args.compose else ''}, {graph}: "
              f"RTF {loop['rtf']:.2f}, latency p50 {loop['latency_p50_ms']:.3f} ms p99 "
              f"{loop['latency_p99_ms']:.3f} ms, missed deadlines {loop['missed_deadlines']} of "
              f"{loop['samples']}, timeouts {loop['command_timeouts']}; load average "
              f"{os.getloadavg()[0]:.2f}")
        events = {path.stem: json.loads(path.read_text()) for path in sorted(out.glob("kneesim-*.json"))}
        if not events:
            print("no event timings came back from the nodes", file=sys.stderr)
            return 1
        offset = next(iter(events.values()))["offset"]
        loop_end = stats.stat().st_mtime - offset
        loop_start = loop_end - loop["wall_s"]
        for name, timed in events.items():
            print(f"GC in the loop, {name}: {gc_in_loop(timed['gc'], loop_start, loop_end)}")
        if args.mode == "realtime":
            samples, period = loop["samples"], loop["sim_s"] / max(loop["samples"], 1)
            attribute_late(loop.get("missed_windows", []), events, samples, period, loop_start, loop_end)
            plant = events.get("kneesim-plant", events.get("kneesim-loop-pair", {}))
            attribute_lost(loop.get("overruns", []), plant, period, loop_start, loop_end)
        for name in spies:
            raw = out / f"{name}.txt"
            if not raw.exists():
                print(f"{name}: no py-spy output ({spies[name].stderr.read()[-300:]})")
                continue
            if args.keep:
                Path(args.keep).mkdir(parents=True, exist_ok=True)
                shutil.copy(raw, Path(args.keep) / f"{args.mode}_{name}.txt")
            print(f"\n{name} (py-spy, share of wall-clock samples):")
            for category, share in summarise(raw).items():
                print(f"  {share * 100:6.1f} %  {category}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
