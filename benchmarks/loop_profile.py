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
garbage collection through ``gc.callbacks``; the collections during the
plant's loop are printed per process and generation (count, total, longest pause).

Needs py-spy (the bench extra) and ptrace rights on the node processes.

Usage::

    python benchmarks/loop_profile.py [--mode lockstep|realtime] [--seconds 20] [--full] [--rate 500]
"""

from __future__ import annotations

import argparse
import collections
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


# Put on the nodes' PYTHONPATH: times every collection; at exit writes the pauses to
# $LOOP_PROFILE_GC/<script>.json as (wall time [s since the epoch], generation, pause [s]).
GC_TIMER = '''
import atexit, gc, json, os, sys, time
_pauses = []
_started = [0.0]
def _gc_timer(phase, info):
    if phase == "start":
        _started[0] = time.perf_counter()
    else:
        _pauses.append((time.time(), info["generation"], time.perf_counter() - _started[0]))
gc.callbacks.append(_gc_timer)
def _write():
    name = os.path.basename(sys.argv[0])
    with open(os.path.join(os.environ["LOOP_PROFILE_GC"], name + ".json"), "w") as out:
        json.dump(_pauses, out)
atexit.register(_write)
'''


def gc_in_loop(path: Path, start: float, end: float) -> str:
    """Collections between wall times ``start`` and ``end`` [s]: count, total, longest pause per generation."""
    pauses = [(g, p) for t, g, p in json.loads(path.read_text()) if start <= t <= end]
    parts = []
    for generation in (0, 1, 2):
        mine = [p for g, p in pauses if g == generation]
        if mine:
            parts.append(f"gen{generation}: {len(mine)} x, {sum(mine) * 1e3:.1f} ms in all, longest "
                         f"{max(mine) * 1e3:.2f} ms")
    return "; ".join(parts) or "no collection"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", default="lockstep", choices=["lockstep", "realtime"])
    parser.add_argument("--seconds", type=float, default=20.0, help="sim seconds the plant runs")
    parser.add_argument("--full", action="store_true", help="the full graph (recorder, tuner), not the pair")
    parser.add_argument("--compose", action="store_true",
                        help="the pair in one process (kneesim launch --compose)")
    parser.add_argument("--pair-options", default="", help="--compose: kneesim-loop-pair's options, e.g. "
                        "'--gc freeze'")
    parser.add_argument("--rate", type=int, default=500, help="py-spy samples per second")
    parser.add_argument("--keep", default="", help="copy py-spy's raw stacks into this folder")
    parser.add_argument("--domain-id", type=int, default=70 + os.getpid() % 10)
    args = parser.parse_args()
    py_spy = shutil.which("py-spy", path=str(Path(sys.executable).parent)) or shutil.which("py-spy")
    if py_spy is None:
        print("py-spy not found: pip install -e '.[bench]'", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        (out / "site").mkdir()
        (out / "site/sitecustomize.py").write_text(GC_TIMER)
        launch_args = argparse.Namespace(subject="AB1", task="treadmill", mode=args.mode, updates=0, seed=0,
                                         compose=args.compose)
        commands = graph_commands(launch_args, out / "bag" if args.full else None)
        keep = set(NODE_NAMES) if args.full else {c.PLANT_NODE, c.FSM_NODE}
        commands = [n for n in commands if n.name in keep]
        stats = out / "stats.json"
        others = [n.name for n in commands if n.name != c.PLANT_NODE] + ([c.FSM_NODE] if args.compose else [])
        node = f"{c.PLANT_NODE}:" if args.compose else ""
        for n in commands:
            if n.name == c.PLANT_NODE:
                n.argv[1:1] = args.pair_options.split()
                n.argv += ["-p", f"{node}duration_s:={args.seconds}", "-p", f"{node}stats_path:={stats}",
                           "-p", f"{node}wait_for_nodes:={','.join(others)}"]
        env = graph_env(args.domain_id)
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(out / "site"), env.get("PYTHONPATH")]))
        env["LOOP_PROFILE_GC"] = str(out)
        supervisor = Supervisor(commands, env)
        profiled = [n for n in commands if n.name in (c.PLANT_NODE, c.FSM_NODE)]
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
        code = supervisor.run(finisher=c.PLANT_NODE)
        attacher.join()
        for spy in spies.values():
            spy.wait(timeout=60)
        if not stats.exists():
            print(f"the graph failed (exit {code}) before the plant ran", file=sys.stderr)
            return 1
        loop = json.loads(stats.read_text())
        print(f"{args.mode}{' composed' if args.compose else ''}, {'full graph' if args.full else 'pair'}: "
              f"RTF {loop['rtf']:.2f}, latency p50 {loop['latency_p50_ms']:.3f} ms p99 "
              f"{loop['latency_p99_ms']:.3f} ms, missed deadlines {loop['missed_deadlines']} of "
              f"{loop['samples']}, timeouts {loop['command_timeouts']}; load average "
              f"{os.getloadavg()[0]:.2f}")
        loop_end = stats.stat().st_mtime
        loop_start = loop_end - loop["wall_s"]
        for path in sorted(out.glob("kneesim-*.json")):
            print(f"GC in the loop, {path.stem}: {gc_in_loop(path, loop_start, loop_end)}")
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
