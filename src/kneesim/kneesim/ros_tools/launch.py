"""``kneesim launch``: start the whole node graph natively, supervise it, stop it cleanly.

No ``ros2 launch`` exists outside a ROS image, so this is the native
supervisor (``ros_ws/`` has the ``ros2 launch`` file for ROS users, with the
same entry points and YAML parameters). Every node is its own process
(the console scripts of ``pyproject.toml``), in its own process group, with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the chosen ``ROS_DOMAIN_ID``.
Each node reads its packaged YAML parameters (``--ros-args --params-file``);
the launch options override subject, task, mode and seed.
With ``--compose`` the 1 kHz pair, plant and fsm_ic, runs as two nodes of one
process (``kneesim-loop-pair``: same node names, parameters and topics, one
executor; supervised as the plant), so that a sample's round trip needs no
second process to be scheduled.

Supervision: a node that exits on its own is reported with its exit code and
the graph is shut down (exit code 1), except the ``impedance_update`` node
ending with 0, which is the normal end of a run (``--updates N`` reached or
the trial finished: it has printed its summary), and the plant ending with 0 after
``--seconds`` of sim time. With ``--restart NODE,...``
a named node that dies (non-zero exit code or a signal; not exit code 2, bad
parameters, which a restart cannot mend) is started again with the same
command line, up to ``--max-restarts`` times, and each restart is reported;
at the end the supervisor prints the restarts per node. The recorder is
always restarted when it dies (:data:`ALWAYS_RESTARTED`): it records the rest
into ``BAG_part2`` and the experiment goes on; ``kneesim bag recover`` gives
the killed part its summary back. A restarted ``fsm_ic`` joins the walk in the
phase its sensors show, puts the latched impedance command in force and ramps
its torque in, while the plant applies damping-only torque; a restarted plant starts its trial again from t = 0,
which ``fsm_ic`` recognises by the stamps going back and answers with a fresh
controller on the impedance in force. SIGINT (Ctrl-C) or SIGTERM
stops the graph: SIGINT to each process group (the plant first, the recorder
last so that it records everything), a grace period, then SIGTERM and SIGKILL.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from gait_sim.subject import body_weight_n, load_subject

from kneesim.ros_tools.sros2_policy import enclave_of
from kneesim_core import contract as c

GRACE_S = 5.0  # SIGINT -> SIGTERM -> SIGKILL steps
PLANT_STOP_S = 1.0  # the most time the plant gets after its SIGINT before the other nodes get theirs
EXIT_BAD_PARAMETERS = 2  # kneesim_core.node_support: a node that cannot start with its parameters
NODE_NAMES = (c.PLANT_NODE, c.FSM_NODE, c.UPDATE_NODE, c.POLICY_NODE, c.RECORDER_NODE)


def _config_dir(package: str) -> Path:
    """A package's folder of YAML parameter files (share/<package>/config in a colcon install)."""
    return Path(importlib.import_module(package).__file__).parent / "config"


@dataclass(frozen=True)
class NodeSpec:
    """One process of the graph as both launchers start it (``kneesim launch`` and graph.launch.py).

    ``params_file`` names a file in the package's ``config/`` folder (None: no ROS parameter
    file); ``overrides`` are ROS parameters given on the command line as ``-p name:=value``
    (values as text, read as YAML by rcl); ``arguments`` precede ``--ros-args``. A process
    running several nodes (``--compose``) lists them in ``members``: each keeps its own
    parameter file and its overrides, given node-specific (``-p node:name:=value``) on the one
    command line, and the process is supervised under ``name``.
    """

    name: str
    package: str
    executable: str
    params_file: str | None = None
    overrides: tuple[tuple[str, str], ...] = ()
    arguments: tuple[str, ...] = ()
    members: tuple[NodeSpec, ...] = ()

    def ros_arguments(self, config_dir: Path | str | Callable[[str], Path | str]) -> list[str]:
        """What follows ``--ros-args``: the parameter file(s), then the overrides.

        ``config_dir`` is the package's config folder, or a function giving a package's (a
        composed process's members come from several packages).
        """
        folder = config_dir if callable(config_dir) else lambda package: config_dir
        # KNEESIM_SECURE=1 (the image's SROS2 mode, ros_ws/sros2_keystore.sh): the process's own
        # enclave, whose permissions allow its nodes only their topics.
        members = self.members or (self,)
        enclave = ["--enclave", enclave_of(tuple(m.name for m in members))] \
            if os.environ.get("KNEESIM_SECURE") == "1" else []
        if self.members:
            return [arg for member in self.members
                    for arg in member._own_arguments(folder(member.package), f"{member.name}:")] + enclave
        return self._own_arguments(folder(self.package), "") + enclave

    def _own_arguments(self, config_dir: Path | str, node_prefix: str) -> list[str]:
        argv = [] if self.params_file is None else ["--params-file", str(Path(config_dir) / self.params_file)]
        for name, value in self.overrides:
            argv += ["-p", f"{node_prefix}{name}:={value}"]
        return argv


def bag_path_for(bag_dir: str | Path, subject: str) -> Path:
    """The bag a launch records: ``<bag_dir>/kneesim_<subject>_<local time>``."""
    return Path(bag_dir) / f"kneesim_{Path(subject).stem}_{datetime.now():%Y%m%d_%H%M%S}"


def graph_definition(subject: str, task: str, mode: str, seed: int | str, updates: int | str,
                     bag_path: Path | str | None, seconds: float | str = 0.0,
                     preset: str = "seed", compose: bool = False) -> list[NodeSpec]:
    """The processes of the graph, in start order (the plant last: it waits for the others).

    ``bag_path`` None: no recorder; ``seconds`` > 0: the plant ends the run after that much
    sim time; ``preset``: the tuner preset of the update node and the policy server
    (``pice_tuner.config``); ``compose``: the 1 kHz pair, plant and fsm_ic, as two nodes of one
    process (``kneesim-loop-pair``, supervised as the plant). This is the one definition both
    launchers read.
    """
    record = bag_path is not None
    waited = [c.FSM_NODE, c.UPDATE_NODE, c.POLICY_NODE] + ([c.RECORDER_NODE] if record else [])
    sim_time = ("use_sim_time", "true")
    # Every node but the plant (the sim-time source) on sim time: one clock for all stamps.
    nodes = [NodeSpec(c.RECORDER_NODE, "kneesim", "kneesim-recorder", overrides=(sim_time,),
                      arguments=("--output", str(bag_path)))] if record else []
    nodes += [
        NodeSpec(c.POLICY_NODE, "pice_tuner", "kneesim-policy-server", "policy_server_node.yaml",
                 (("seed", str(seed)), ("tuner_preset", preset), sim_time)),
        NodeSpec(c.UPDATE_NODE, "pice_tuner", "kneesim-impedance-update", "update_node.yaml",
                 (("task", task), ("stop_after_updates", str(updates)), ("tuner_preset", preset), sim_time)),
        NodeSpec(c.FSM_NODE, "knee_fsm_ic", "kneesim-fsm-ic", "fsm_node.yaml",
                 (("body_weight_n", repr(body_weight_n(load_subject(subject)))), ("mode", mode), sim_time)),
        NodeSpec(c.PLANT_NODE, "gait_sim", "kneesim-plant", "plant_node.yaml",
                 (("subject", subject), ("task", task), ("seed", str(seed)), ("mode", mode),
                  ("wait_for_nodes", ",".join(waited)))
                 + ((("duration_s", str(float(seconds))),) if float(seconds) > 0 else ())),
    ]
    if compose:
        *others, fsm, plant = nodes
        nodes = [*others, NodeSpec(c.PLANT_NODE, "kneesim", "kneesim-loop-pair", members=(fsm, plant))]
    return nodes


def finishers(seconds: float | str = 0.0) -> frozenset[str]:
    """The nodes whose exit with 0 is the normal end of a run: impedance_update, and the plant
    when it runs for ``seconds`` of sim time."""
    return frozenset({c.UPDATE_NODE} | ({c.PLANT_NODE} if float(seconds) > 0 else set()))


FINISH, RESTART, SHUTDOWN = "finish", "restart", "shutdown"
# Restarted on a crash whatever ``restart`` says: losing the recorder must not end an
# experiment (issue 24); a restarted recorder writes the rest of the run into BAG_part2.
ALWAYS_RESTARTED = frozenset({c.RECORDER_NODE})


def exit_action(name: str, returncode: int, restarts: int, restart: frozenset[str], max_restarts: int,
                finisher: str | frozenset[str] | None = c.UPDATE_NODE) -> str:
    """What a launcher does when node ``name`` exits with ``returncode`` (negative: killed by a signal).

    FINISH: a finisher (a node name or a set of them) ended with 0, the normal end of a run;
    RESTART: a node named in ``restart`` or in :data:`ALWAYS_RESTARTED` died (not 0, not
    EXIT_BAD_PARAMETERS, which a restart cannot mend) and has been restarted fewer than
    ``max_restarts`` times; SHUTDOWN otherwise: every node is required, so the graph stops in order.
    """
    finished = name == finisher if isinstance(finisher, str) else finisher is not None and name in finisher
    if finished and returncode == 0:
        return FINISH
    if (name in restart | ALWAYS_RESTARTED and returncode not in (0, EXIT_BAD_PARAMETERS)
            and restarts < max_restarts):
        return RESTART
    return SHUTDOWN


def shutdown_order(names: list[str]) -> list[str]:
    """The order SIGINT reaches the nodes: the plant first (it stops the clock), the recorder last."""
    return sorted(names, key=lambda name: (name != c.PLANT_NODE, name == c.RECORDER_NODE))


def parse_restart(text: str, compose: bool = False) -> frozenset[str]:
    """``--restart fsm_ic,plant`` as a set of node names; ValueError names unknown ones, and
    fsm_ic when it runs in the plant's process (``compose``: restart the plant, the pair)."""
    restart = frozenset(name.strip() for name in text.split(",") if name.strip())
    if restart - set(NODE_NAMES):
        raise ValueError(f"unknown node(s) {sorted(restart - set(NODE_NAMES))}; "
                         f"nodes are {', '.join(NODE_NAMES)}")
    if compose and c.FSM_NODE in restart:
        raise ValueError(f"{c.FSM_NODE} runs in the {c.PLANT_NODE}'s process with --compose: "
                         f"restart {c.PLANT_NODE} (the pair)")
    return restart


@dataclass
class NodeProcess:
    """A started node: its name, command line and process."""

    name: str
    argv: list[str]
    process: subprocess.Popen | None = None

    def signal(self, signum: int) -> None:
        if self.process is not None and self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signum)


def _executable(name: str) -> str | None:
    """The console script ``name`` next to this Python (the venv) or on PATH."""
    local = Path(sys.executable).parent / name
    return str(local) if local.exists() else shutil.which(name)


def graph_commands(args: argparse.Namespace, bag_path: Path | None) -> list[NodeProcess]:
    """The command line of every node of ``graph_definition``, in start order."""
    nodes = []
    for spec in graph_definition(args.subject, args.task, args.mode, args.seed, args.updates, bag_path,
                                 getattr(args, "seconds", 0.0), getattr(args, "preset", "seed"),
                                 getattr(args, "compose", False)):
        exe = _executable(spec.executable)
        if exe is None:
            raise FileNotFoundError(f"console script {spec.executable} not found (is the project installed?)")
        argv = [exe, *spec.arguments]
        if spec.params_file is not None or spec.overrides or spec.members:
            argv += ["--ros-args", *spec.ros_arguments(_config_dir)]
        nodes.append(NodeProcess(spec.name, argv))
    return nodes


class Supervisor:
    """Starts the node processes, watches them and stops them all."""

    def __init__(self, nodes: list[NodeProcess], env: dict[str, str], restart: frozenset[str] = frozenset(),
                 max_restarts: int = 5) -> None:
        self.nodes = nodes
        self.env = env
        self.restart = restart
        self.max_restarts = max_restarts
        self.restarts = {n.name: 0 for n in nodes}
        self._stop: int | None = None

    def _on_signal(self, signum: int, frame) -> None:
        self._stop = signum

    def run(self, finisher: str | frozenset[str] | None = c.UPDATE_NODE) -> int:
        """Start every node and wait; returns 0 for a normal end or a signal, 1 if a node died."""
        previous = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            for n in self.nodes:
                n.process = subprocess.Popen(n.argv, env=self.env, start_new_session=True)
            code = self._watch(finisher)
        finally:
            self.shutdown()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        return code

    def _watch(self, finisher: str | frozenset[str] | None) -> int:
        while self._stop is None:
            for n in self.nodes:
                rc = n.process.poll()
                if rc is None:
                    continue
                action = exit_action(n.name, rc, self.restarts[n.name], self.restart, self.max_restarts,
                                     finisher)
                if action == FINISH:
                    print(f"[launch] {n.name} finished", flush=True)
                    return 0
                if action == RESTART:
                    self.restarts[n.name] += 1
                    print(f"[launch] node {n.name} exited with code {rc}; restarting it "
                          f"(restart {self.restarts[n.name]} of {self.max_restarts})",
                          file=sys.stderr, flush=True)
                    n.process = subprocess.Popen(n.argv, env=self.env, start_new_session=True)
                    continue
                print(f"[launch] node {n.name} exited with code {rc}; shutting the graph down",
                      file=sys.stderr, flush=True)
                return 1
            time.sleep(0.1)
        print(f"[launch] {signal.Signals(self._stop).name}: stopping the graph", file=sys.stderr, flush=True)
        return 0

    def report(self) -> str:
        """One line: the restarts per node."""
        return "[launch] restarts: " + ", ".join(f"{name} {k}" for name, k in self.restarts.items())

    def shutdown(self) -> None:
        """SIGINT the plant, then the other nodes, then the recorder; escalate to SIGTERM, SIGKILL."""
        by_name = {n.name: n for n in self.nodes}
        order = [by_name[name] for name in shutdown_order(list(by_name))]
        for n in order:
            n.signal(signal.SIGINT)
            self._wait([n], PLANT_STOP_S if n.name == c.PLANT_NODE else 0.0)
        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            running = [n for n in order if n.process is not None and n.process.poll() is None]
            if not running:
                return
            if signum != signal.SIGINT:
                print(f"[launch] {signal.Signals(signum).name} to {[n.name for n in running]}", file=sys.stderr)
                for n in running:
                    n.signal(signum)
            self._wait(running, GRACE_S)

    @staticmethod
    def _wait(nodes: list[NodeProcess], timeout: float) -> None:
        end = time.monotonic() + timeout
        for n in nodes:
            if n.process is None:
                continue
            with contextlib.suppress(subprocess.TimeoutExpired):
                n.process.wait(timeout=max(0.0, end - time.monotonic()))


def graph_env(domain_id: int | None) -> dict[str, str]:
    """The environment of every node: this one, discovery on this host, the domain id."""
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", c.DISCOVERY_RANGE)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def launch(args: argparse.Namespace) -> int:
    """``kneesim launch``: the graph until ``--updates`` updates, the trial's end or a signal."""
    if args.updates < 0 or args.seconds < 0:
        print("kneesim launch: --updates and --seconds must be >= 0", file=sys.stderr)
        return 2
    try:
        restart = parse_restart(args.restart, args.compose)
    except ValueError as error:
        print(f"kneesim launch: --restart: {error}", file=sys.stderr)
        return 2
    record = not args.no_bag and _executable("kneesim-recorder") is not None
    if not args.no_bag and not record:
        print("[launch] kneesim-recorder is not installed: not recording", file=sys.stderr)
    bag_path = None
    if record:
        bag_path = bag_path_for(args.bag_dir, args.subject)
        Path(args.bag_dir).mkdir(parents=True, exist_ok=True)
    try:
        nodes = graph_commands(args, bag_path)
    except FileNotFoundError as error:
        print(f"kneesim launch: {error}", file=sys.stderr)
        return 2
    supervisor = Supervisor(nodes, graph_env(args.domain_id), restart, args.max_restarts)
    code = supervisor.run(finishers(args.seconds))
    if restart or any(supervisor.restarts.values()):
        print(supervisor.report(), flush=True)
    if bag_path is not None:
        # A restarted recorder records the rest of the run into BAG_part2, _part3, ...
        parts = sorted(bag_path.parent.glob(f"{bag_path.name}_part*"),
                       key=lambda part: int(part.name.rsplit("part", 1)[1]))
        print(f"bag: {bag_path}" + "".join(f"\nbag (after a recorder restart): {p}" for p in parts), flush=True)
    return code


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--subject", default="AB1", help="AB1, AB2, TF1, TF2 or a subject YAML")
    parser.add_argument("--task", default="treadmill", choices=["treadmill", "level_ground"])
    parser.add_argument("--mode", default="lockstep", choices=["lockstep", "realtime"],
                        help="lockstep: the plant waits for each command; realtime: wall-clock paced")
    parser.add_argument("--updates", type=int, default=0,
                        help="stop after this many impedance updates (0: at the trial's end)")
    parser.add_argument("--seconds", type=float, default=0.0,
                        help="stop after this much sim time [s] (0: no limit)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the plant and the policies")
    parser.add_argument("--preset", default="seed", choices=["seed", "calibrated"],
                        help="tuner preset of the update node and the policy server (pice_tuner.config)")
    parser.add_argument("--bag-dir", default="bags", help="folder of the recorded bags")
    parser.add_argument("--no-bag", action="store_true", help="do not start the recorder")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: inherited)")
    parser.add_argument("--restart", default="", metavar="NODE[,NODE]",
                        help="restart these nodes when they crash (" + ", ".join(NODE_NAMES) + ")")
    parser.add_argument("--max-restarts", type=int, default=5, help="restarts per node before giving up")
    parser.add_argument("--compose", action="store_true",
                        help="run plant and fsm_ic (the 1 kHz pair) as two nodes in one process, on one "
                        "executor (same names and topics; the process is supervised as the plant)")


def add_cli(commands: argparse._SubParsersAction) -> None:
    """Register ``kneesim launch`` on the umbrella command's subparsers."""
    parser = commands.add_parser(
        "launch", help="start the whole node graph as separate processes and supervise it",
        description="Start plant, fsm_ic, impedance_update, pice_policy_server and the recorder as "
        "separate processes (DDS on this host only), run until --updates updates, the trial's end "
        "or Ctrl-C, print the tuning summary and the bag path.",
    )
    add_arguments(parser)
    parser.set_defaults(run=launch)
