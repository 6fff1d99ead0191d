"""Faults of the graph, measured on recorded bags and logs (issue 8, tests 1, 2 and 4).

Real processes over DDS: the plant with a fault file, ``fsm_ic`` and the
recorder, each test in its own ROS_DOMAIN_ID. The bag holds the sensor samples
as published (after the faults), the torque commands, the faults reported by
both nodes and ``/diagnostics``; the response of the controller is measured
there:

- lockstep, every fault class once: the load-cell dropout trips the sample
  watchdog on the first sample after the gap (stamp clock), the next
  ``watchdog_recover_samples`` commands are exactly the damping-only torque
  of their sample and the controller then recovers by itself; every command
  stays within the device limit, the motor faults show in the applied torque,
  and the phases only ever advance in order;
- real time: a dropout and a latency trip the watchdog on the wall clock
  within the window (plus scheduling tolerance) and both recover;
- the policy server SIGKILLed mid-trial: tuning goes on with the last
  policy, the restarted server resumes from its saved bank, and every update
  reaches ``fsm_ic`` exactly once while every request's samples reach the
  server exactly once;
- ``kneesim launch --restart``: a SIGKILLed controller and plant are
  restarted, reported, and rejoin the tuning;
- fuzz: random and malformed messages on every input topic of every node and
  random parameter requests for a bounded time: no node dies, and every
  refusal is in the node's log.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from array import array
from pathlib import Path

import numpy as np
import pytest
from knee_fsm_ic.impedance import Phase
from knee_fsm_ic.watchdog import damping_torque
from kneesim.ros_tools.bag import info, read_messages, recover
from kneesim_core.codecs import (
    FSM_STATE_WIDTH,
    IMPEDANCE_INDEX,
    IMPEDANCE_WIDTH,
    REQUEST_HEAD,
    SAMPLE_WIDTH,
    decode_fsm_state,
    decode_impedance,
    decode_impedance_command,
    decode_request,
    decode_status,
)
from kneesim_core.phases import IMPEDANCE_SIZE
from std_msgs.msg import MultiArrayDimension
from test_graph_bad_input import FSM_IC

from kneesim_core import contract as c

BIN = Path(sys.executable).parent
_domains = itertools.count()
LIMIT_NM = 80.0
DAMPING = 0.05  # fsm_node.yaml safe_damping_nms_per_deg
RECOVER = 20  # fsm_node.yaml watchdog_recover_samples
WINDOW_S = 0.02

# Starts half a period after a sample time, so that which samples a fault covers is unambiguous.
LOCKSTEP_FAULTS = """
faults:
  - {kind: load_dropout, start_s: 2.0005, duration_s: 0.1}
  - {kind: encoder_frozen, start_s: 2.6005, duration_s: 0.2}
  - {kind: encoder_spikes, start_s: 3.0005, duration_s: 0.3, magnitude: 0.3, probability: 0.05}
  - {kind: encoder_noise, start_s: 3.5005, duration_s: 0.3, magnitude: 0.02}
  - {kind: load_bias, start_s: 4.0005, duration_s: 0.4, magnitude: 150.0}
  - {kind: load_drift, start_s: 4.6005, duration_s: 0.4, magnitude: 300.0}
  - {kind: torque_saturation, start_s: 5.2005, duration_s: 0.4, magnitude: 10.0}
  - {kind: weak_motor, start_s: 5.8005, duration_s: 0.4, magnitude: 0.5}
  - {kind: latency, start_s: 6.4005, duration_s: 0.2, magnitude: 0.03}
"""
REALTIME_FAULTS = """
faults:
  - {kind: load_dropout, start_s: 1.5, duration_s: 0.1}
  - {kind: latency, start_s: 2.5, duration_s: 0.3, magnitude: 0.05}
"""


def own_domain(offset: int) -> tuple[int, dict[str, str]]:
    """A ROS_DOMAIN_ID of this test's own (1..100) and the environment of its processes."""
    domain = 1 + (os.getpid() * 7 + offset + next(_domains)) % 100
    return domain, {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def run_graph(tmp_path: Path, mode: str, faults: str, duration_s: float) -> dict:
    """Plant + fsm_ic + recorder until the plant's duration; the bag's contents by topic."""
    domain, env = own_domain(20)
    fault_file = tmp_path / "faults.yaml"
    fault_file.write_text(faults)
    bag = tmp_path / "bag"
    logs = {name: open(tmp_path / f"{name}.log", "w") for name in ("recorder", "fsm", "plant")}  # noqa: SIM115
    recorder = subprocess.Popen([sys.executable, "-m", "kneesim.ros_tools.recorder_node", "-o", str(bag),
                                 "--flush-interval", "0.2", "--discovery-period", "0.2"],
                                env=env, stdout=logs["recorder"], stderr=subprocess.STDOUT)
    fsm = subprocess.Popen([*FSM_IC, "-p", f"mode:={mode}"],
                           env=env, stdout=logs["fsm"], stderr=subprocess.STDOUT)
    plant = subprocess.Popen([str(BIN / "kneesim-plant"), "--ros-args", "-p", f"mode:={mode}",
                              "-p", f"duration_s:={duration_s}", "-p", f"faults_file:={fault_file}",
                              "-p", "stop_on_fall:=false", "-p", "wait_for_nodes:=fsm_ic,recorder",
                              "-p", "settle_s:=1.0", "-p", f"stats_path:={tmp_path / 'plant.json'}"],
                             env=env, stdout=logs["plant"], stderr=subprocess.STDOUT)
    try:
        plant_rc = plant.wait(timeout=240)
        time.sleep(0.5)  # the last commands and faults reach the recorder
        assert fsm.poll() is None, (tmp_path / "fsm.log").read_text()
        for proc in (fsm, recorder):
            proc.send_signal(signal.SIGINT)
            assert proc.wait(timeout=30) == 0
    finally:
        for proc in (plant, fsm, recorder):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        for log in logs.values():
            log.close()
    assert plant_rc == 0, (tmp_path / "plant.log").read_text()
    out: dict = {"joint": {}, "command": {}, "state": [], "faults": [], "events": [], "diagnostics": [],
                 "log_ns": {}, "fsm_log": (tmp_path / "fsm.log").read_text(),
                 "plant_stats": json.loads((tmp_path / "plant.json").read_text())}
    wanted = [c.JOINT_STATE.name, c.TORQUE_COMMAND.name, c.FSM_STATE.name, c.FAULT.name, c.GAIT_EVENT.name,
              c.DIAGNOSTICS.name]
    for topic, log_ns, msg in read_messages(bag, wanted):
        if topic == c.JOINT_STATE.name:
            k = ns(msg.header.stamp)
            out["joint"][k] = (msg.position[0], msg.velocity[0], msg.effort[0])
            out["log_ns"][k] = log_ns
        elif topic == c.TORQUE_COMMAND.name:
            out["command"][ns(msg.header.stamp)] = (msg.effort[0], log_ns)
        elif topic == c.FSM_STATE.name:
            out["state"].append(list(decode_fsm_state(msg)))
        elif topic == c.GAIT_EVENT.name:
            values = decode_status(msg).values
            out["events"].append((values["from"], values["to"]))
        else:
            status = decode_status(msg)
            key = "faults" if topic == c.FAULT.name else "diagnostics"
            out[key].append({"name": status.name, "message": status.message, "level": status.level,
                             "stamp_ns": status.stamp_ns, "log_ns": log_ns, **status.values})
    return out


def assert_phases_in_order(events: list[tuple[str, str]]) -> None:
    assert len(events) > 8
    for old, new in events:
        if old == c.SAFE_PHASE_NAME:
            assert new == "STF"
        else:
            assert new == Phase[old].next().name, (old, new)


def watchdog_faults(faults: list[dict]) -> list[dict]:
    return [f for f in faults if f["name"] == "fsm_ic/watchdog"]


def test_every_fault_class_in_lockstep(tmp_path):
    bag = run_graph(tmp_path, "lockstep", LOCKSTEP_FAULTS, 7.0)
    joint, command = bag["joint"], bag["command"]
    ms = 1_000_000
    # Every fault class was injected and cleared, as the plant reported it.
    injected = [f["kind"] for f in bag["faults"] if f["name"] == "plant/fault_injected"]
    cleared = [f["kind"] for f in bag["faults"] if f["name"] == "plant/fault_cleared"]
    kinds = ["load_dropout", "encoder_frozen", "encoder_spikes", "encoder_noise", "load_bias", "load_drift",
             "torque_saturation", "weak_motor", "latency"]
    assert injected == kinds and cleared == kinds

    # Torque within the device limit on every command, and finite.
    assert len(command) > 6000
    assert all(abs(tau) <= LIMIT_NM for tau, _ in command.values())

    # Load-cell dropout 2.0 .. 2.1 s: the samples 2.001 .. 2.100 s lack their load, fsm_ic gets none of
    # them; the first sample after the gap (2.101 s) trips the watchdog on the stamp clock.
    assert all(k not in command for k in range(2001 * ms, 2101 * ms, ms))
    trips = watchdog_faults(bag["faults"])
    assert [f["level"] for f in trips] == [2, 0], trips  # ERROR (tripped) then OK (recovered)
    assert "101.0 ms (stamp clock) after t=2.000 s" in trips[0]["message"]
    assert trips[0]["stamp_ns"] == 2101 * ms
    # Damping-only torque on the trip sample and the next RECOVER - 1, impedance control from then on.
    for k in range(2101, 2101 + RECOVER):
        velocity = joint[k * ms][1]
        assert command[k * ms][0] == pytest.approx(damping_torque(velocity, DAMPING, LIMIT_NM), abs=1e-12), k
    assert trips[1]["stamp_ns"] == (2101 + RECOVER) * ms
    recovered = command[(2101 + RECOVER) * ms][0]
    velocity = joint[(2101 + RECOVER) * ms][1]
    assert recovered != pytest.approx(damping_torque(velocity, DAMPING, LIMIT_NM))

    # Motor faults, on the applied torque (the joint state's effort is what the motor delivered at that
    # step, for the command of the sample before it).
    def applied(k: int) -> tuple[float, float]:
        return joint[k * ms][2], command[(k - 1) * ms][0]

    saturated = [applied(k) for k in range(5202, 5600)]
    assert max(abs(effort) for effort, _ in saturated) <= 10.0 + 1e-9
    assert any(abs(cmd) > 10.0 for _, cmd in saturated)  # the fault did limit something
    for effort, cmd in (applied(k) for k in range(5802, 6200)):
        assert effort == pytest.approx(0.5 * max(-LIMIT_NM, min(LIMIT_NM, cmd)), abs=1e-9)
    for effort, cmd in (applied(k) for k in range(1000, 1990)):
        assert effort == pytest.approx(max(-LIMIT_NM, min(LIMIT_NM, cmd)), abs=1e-9)

    # Frozen encoder 2.6 .. 2.8 s: the angle published is constant, velocity 0.
    frozen = {joint[k * ms][:2] for k in range(2601, 2800)}
    assert len(frozen) == 1 and next(iter(frozen))[1] == 0.0
    # Latency 6.4 .. 6.6 s: 30 samples go out late, none is lost, the plant held its command meanwhile.
    assert all(k * ms in joint for k in range(6000, 6990))

    # The phases only ever advanced in order, through every fault.
    assert_phases_in_order(bag["events"])
    # /diagnostics of both nodes, with the watchdog's counters.
    names = {d["name"] for d in bag["diagnostics"]}
    assert {c.PLANT_NODE, c.FSM_NODE} <= names
    last_fsm = [d for d in bag["diagnostics"] if d["name"] == c.FSM_NODE][-1]
    assert last_fsm["watchdog_trips"] == "1" and last_fsm["watchdog_recoveries"] == "1"


def test_realtime_dropout_and_latency_trip_the_watchdog_within_the_window(tmp_path):
    bag = run_graph(tmp_path, "realtime", REALTIME_FAULTS, 4.0)
    command = bag["command"]
    assert all(abs(tau) <= LIMIT_NM for tau, _ in command.values())
    trips = [f for f in watchdog_faults(bag["faults"]) if f["level"] == 2]
    recoveries = [f for f in watchdog_faults(bag["faults"]) if f["level"] == 0]
    # Each injected gap trips the watchdog (a loaded machine may add trips of its own: counted, not failed).
    for start in (1.5, 2.5):
        tripped = [f for f in trips if start - 0.001 <= f["stamp_ns"] * 1e-9 <= start + 0.01]
        assert tripped, (start, trips)
        trip = tripped[0]
        # Within the window: fsm_ic's own measure of the silence when it tripped (wall clock, the
        # window plus its wake-up latency), and the bag's, from the last command fsm_ic sent (its last
        # complete sample: a dropout lets joint states through) to the trip, with the recorder's delays.
        assert trip["clock"] == "wall" and WINDOW_S <= float(trip["gap_ms"]) * 1e-3 <= WINDOW_S + 0.005, trip
        last = max(k for k in command if k < trip["stamp_ns"])
        delay_s = (trip["log_ns"] - command[last][1]) * 1e-9
        # The upper bound holds the recorder's own scheduling delay (0.15 s seen once in a full suite
        # run): fsm_ic's measure above is the window check, this one that the trip is in the bag.
        assert WINDOW_S - 0.002 <= delay_s <= WINDOW_S + 0.3, delay_s
        # A damping-only command went out at once (stamped 1 ns after the last sample).
        assert trip["stamp_ns"] in command
        # ... and the controller recovered by itself once samples were regular again.
        assert any(r["stamp_ns"] > trip["stamp_ns"] for r in recoveries)
    assert len(recoveries) >= 2 and not bag["fsm_log"].count("Traceback")
    assert_phases_in_order(bag["events"])
    # The plant reports how long after each tick its sample went out: the part of the 1 ms
    # period the controller cannot use (the soak explains missed deadlines by it).
    stats = bag["plant_stats"]
    assert 0.0 < stats["publish_offset_p50_ms"] <= stats["publish_offset_p99_ms"], stats
    assert stats["publish_offset_p50_ms"] < 1.0, stats
    assert 0 <= stats["missed_deadlines"] < stats["samples"], stats


# -- issue 8 test 2: the policy server killed mid-trial and restarted --------------------------------

def wait_for(path: Path, text: str, count: int = 1, timeout: float = 180.0, procs=()) -> str:
    end = time.monotonic() + timeout
    while True:
        log = path.read_text()
        if log.count(text) >= count:
            return log
        assert time.monotonic() < end, f"{text!r} x{count} not seen in {timeout} s:\n{log[-3000:]}"
        for proc in procs:
            assert proc.poll() is None, f"a process ended early:\n{log[-3000:]}"
        time.sleep(0.1)


def test_tuning_survives_the_policy_server_being_killed_and_resumes_with_it(tmp_path):
    updates = 7
    domain, env = own_domain(60)
    env["PYTHONUNBUFFERED"] = "1"
    bag, save = tmp_path / "bag", tmp_path / "policies.npz"
    procs: dict[str, subprocess.Popen] = {}
    logs = {}

    def start(name: str, argv: list[str]) -> subprocess.Popen:
        logs[name] = tmp_path / f"{name}.log"
        with open(logs[name], "a") as log:
            procs[name] = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)
        return procs[name]

    server = [str(BIN / "kneesim-policy-server"), "--ros-args", "-p", f"save_path:={save}"]
    try:
        start("recorder", [sys.executable, "-m", "kneesim.ros_tools.recorder_node", "-o", str(bag),
                           "--flush-interval", "0.2", "--discovery-period", "0.2"])
        start("server", server)
        start("update", [str(BIN / "kneesim-impedance-update"), "--ros-args",
                         "-p", f"stop_after_updates:={updates}", "-p", "action_timeout_s:=1.0",
                         "-p", "use_sim_time:=true"])
        start("fsm", FSM_IC)
        start("plant", [str(BIN / "kneesim-plant"), "--ros-args", "-p", "settle_s:=1.0",
                        "-p", "wait_for_nodes:=fsm_ic,impedance_update,pice_policy_server,recorder"])
        wait_for(logs["update"], "update 1:", procs=list(procs.values()))
        procs["server"].kill()  # SIGKILL: no chance to save on exit
        procs["server"].wait()
        wait_for(logs["update"], "acting locally", count=2, procs=[procs["update"], procs["plant"]])
        start("server", server)  # the same save_path: it resumes
        assert procs["update"].wait(timeout=300) == 0, logs["update"].read_text()[-3000:]
        time.sleep(1.0)  # the last command and the acknowledgements reach their subscribers
    finally:
        for name in ("plant", "fsm", "server", "recorder", "update"):
            proc = procs.get(name)
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
    update_log, server_log = logs["update"].read_text(), logs["server"].read_text()
    assert f"tuning summary: {updates} updates" in update_log
    local = [int(line.split("update ")[1].split(":")[0]) for line in update_log.splitlines()
             if "acting locally" in line]
    assert len(local) >= 2 and len(set(local)) == len(local)
    # The restarted server resumed from the bank the first one saved, with its answers.
    resumed = [line for line in server_log.splitlines() if "resumed from" in line]
    assert len(resumed) == 1 and str(save) in resumed[0]
    # Every update went to fsm_ic once, in order: none lost, none applied twice.
    messages: dict[str, list] = {c.IMPEDANCE_COMMAND.name: [], c.TUNER_UPDATE.name: [], c.IMPEDANCE.name: [],
                                 c.PICE_REQUEST.name: []}
    for topic, _, msg in read_messages(bag, list(messages)):
        messages[topic].append(msg)
    commands = [round(decode_impedance_command(m).index) for m in messages[c.IMPEDANCE_COMMAND.name]]
    assert commands == list(range(updates))
    summaries = [int(decode_status(m).values["index"]) for m in messages[c.TUNER_UPDATE.name]]
    assert summaries == list(range(updates))
    in_force = [round(decode_impedance(m).index) for m in messages[c.IMPEDANCE.name]]
    assert in_force[0] == -1 and in_force[1:] == sorted(set(in_force[1:]))  # each at most once, in order
    # Every local request was acknowledged by the restarted server, which recorded its samples once: the
    # saved answers hold each index once, and the saved bank holds each request's valid samples once.
    for k in local:
        assert f"policy server acknowledged request {k}" in update_log
    answered = json.loads((tmp_path / "policies.npz.answered.json").read_text())
    assert sorted(int(k) for k in answered) == list(range(updates))
    requests = {}
    for m in messages[c.PICE_REQUEST.name]:
        request = decode_request(m)
        requests.setdefault(request.index, request.samples.rows())
    assert sorted(requests) == list(range(updates))
    sent = sum(int(np.isfinite(rows).all(axis=1).sum()) for rows in requests.values())
    with np.load(save) as saved:
        assert len(saved["data_g"]) == sent


# -- the supervisor restarts crashed nodes, which rejoin the graph ------------------------------------

def child_pid(parent: int, script: str, timeout: float = 30.0) -> int:
    """The pid of ``parent``'s child process running the console script ``script``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for pid in Path(f"/proc/{parent}/task/{parent}/children").read_text().split():
            try:
                cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            except FileNotFoundError:
                continue
            if any(part.endswith(script.encode()) for part in cmdline):
                return int(pid)
        time.sleep(0.1)
    raise AssertionError(f"no child {script} of {parent}")


def test_launch_restarts_a_crashed_controller_and_plant_and_they_rejoin(tmp_path):
    domain, _ = own_domain(80)
    log_path = tmp_path / "launch.log"
    with open(log_path, "w") as log:
        launch = subprocess.Popen([str(BIN / "kneesim"), "launch", "--updates", "3", "--no-bag",
                                   "--domain-id", str(domain), "--restart", "fsm_ic,plant"],
                                  stdout=log, stderr=subprocess.STDOUT,
                                  env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        wait_for(log_path, "update 0:", procs=[launch])
        os.kill(child_pid(launch.pid, "kneesim-fsm-ic"), signal.SIGKILL)
        wait_for(log_path, "node fsm_ic exited with code -9; restarting it (restart 1 of 5)", procs=[launch])
        wait_for(log_path, "torque commands are back", procs=[launch])  # the new controller answers
        wait_for(log_path, "update 1:", procs=[launch])
        os.kill(child_pid(launch.pid, "kneesim-plant"), signal.SIGKILL)
        wait_for(log_path, "node plant exited with code -9; restarting it (restart 1 of 5)", procs=[launch])
        assert launch.wait(timeout=300) == 0
    finally:
        if launch.poll() is None:
            launch.send_signal(signal.SIGINT)
            launch.wait(timeout=60)
    output = log_path.read_text()
    # Both rejoined: fsm_ic recognised the new trial, the update node discarded its stride in progress, and
    # the tuning went on to its end on the restarted nodes.
    assert "plant restarted (1); fresh controller on the impedance in force" in output
    assert "the stream restarted; the stride in progress is discarded" in output
    after = output[output.index("node plant exited"):]
    assert "update 2:" in after and "tuning summary: 3 updates" in after
    assert "[launch] restarts: " in output and "fsm_ic 1" in output and "plant 1" in output


def test_launch_restarts_a_killed_recorder_and_the_run_goes_on_into_the_next_part(tmp_path):
    """Issue 24: losing the recorder does not end the experiment; the rest is in BAG_part2."""
    domain, _ = own_domain(85)
    log_path = tmp_path / "launch.log"
    with open(log_path, "w") as log:
        # Three updates, the kill at the first: eight strides (about 9 s) are left after the kill, so a
        # restarted recorder that takes a few seconds to start on a loaded machine still records some.
        launch = subprocess.Popen([str(BIN / "kneesim"), "launch", "--updates", "3", "--bag-dir",
                                   str(tmp_path / "bags"), "--domain-id", str(domain)],
                                  stdout=log, stderr=subprocess.STDOUT,
                                  env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        wait_for(log_path, "update 0:", procs=[launch])
        os.kill(child_pid(launch.pid, "kneesim-recorder"), signal.SIGKILL)
        wait_for(log_path, "node recorder exited with code -9; restarting it (restart 1 of 5)", procs=[launch])
        assert launch.wait(timeout=300) == 0, log_path.read_text()[-3000:]
    finally:
        if launch.poll() is None:
            launch.send_signal(signal.SIGINT)
            launch.wait(timeout=60)
    output = log_path.read_text()
    assert "tuning summary: 3 updates" in output and "[launch] restarts: " in output and "recorder 1" in output
    assert "bag (after a recorder restart): " in output
    (first,) = [p for p in (tmp_path / "bags").iterdir() if not p.name.endswith("_part2")]
    second = first.with_name(first.name + "_part2")
    assert info(second).complete and not info(first).complete
    assert recover(first).kept and info(first).complete  # kneesim bag recover: the killed part reads again
    stamps = [[m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
               for _, _, m in read_messages(bag, [c.JOINT_STATE.name])] for bag in (first, second)]
    # The second part goes on from where the first stopped (what the killed one had flushed) to the end.
    assert stamps[0] and stamps[1] and stamps[1][0] > stamps[0][0] and stamps[1][-1] > stamps[0][-1] + 1.0


def test_retrain_service_on_the_default_launch_trains_on_the_samples_received(tmp_path):
    """Issue 25: /pice/retrain_offline answers on the default parameters (no offline_data): before any
    sample with a refusal, then by retraining offline on what the server has received, and the new
    policy goes out on /pice/policy."""
    import rclpy
    import rclpy.executors
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger

    domain, env = own_domain(95)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("retrain_client", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    policies: list[np.ndarray] = []
    node.create_subscription(Float64MultiArray, c.PICE_POLICY.name, lambda m: policies.append(np.array(m.data)),
                             c.qos_profile(c.PICE_POLICY.qos))
    actions: list[np.ndarray] = []
    node.create_subscription(Float64MultiArray, c.PICE_ACTION.name, lambda m: actions.append(np.array(m.data)),
                             c.qos_profile(c.PICE_ACTION.qos))
    pub = node.create_publisher(Float64MultiArray, c.PICE_REQUEST.name, c.qos_profile(c.PICE_REQUEST.qos))
    client = node.create_client(Trigger, c.RETRAIN_SERVICE[0])
    log_path = tmp_path / "server.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([str(BIN / "kneesim-policy-server"), "--ros-args", "-p",
                                 "request_publisher:=retrain_client"], env=env, stdout=log,
                                stderr=subprocess.STDOUT)

    def call() -> Trigger.Response:
        future = client.call_async(Trigger.Request())
        executor.spin_until_future_complete(future, timeout_sec=60)
        assert future.done(), log_path.read_text()[-2000:]
        return future.result()

    try:
        assert client.wait_for_service(timeout_sec=60), log_path.read_text()
        first = call()
        assert not first.success and "no samples received yet" in first.message
        # One request carrying 12 transitions per phase of a linear system, as impedance_update sends them.
        rng = np.random.default_rng(0)
        rows = []
        for phase in range(4):
            for _ in range(12):
                x, u = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 3)
                x_next = 0.8 * x + 0.3 * u[:2] - 0.1 * u[2]
                rows += [phase, *x, *u, float(x @ x + 0.01 * u @ u), *x_next]
        request = Float64MultiArray(data=[0.0, 0.0, *[0.1] * 8, *rows])
        end = time.monotonic() + 60
        while pub.get_subscription_count() == 0:
            assert time.monotonic() < end, "the policy server did not subscribe"
            time.sleep(0.02)
        end = time.monotonic() + 60
        while not (policies and actions):  # the latched policy of start-up; the request answered
            assert time.monotonic() < end, (len(policies), len(actions), log_path.read_text()[-2000:])
            pub.publish(request)  # answered once: a repeated index is served from the answers
            executor.spin_once(timeout_sec=0.2)
        second = call()
        assert second.success, second.message
        assert "retrained from the 48 samples received so far" in second.message
        end = time.monotonic() + 30
        while policies[-1][0] <= policies[0][0]:  # the version, then the Q matrices
            assert time.monotonic() < end, [p[0] for p in policies]
            executor.spin_once(timeout_sec=0.1)
        assert not np.array_equal(policies[-1][1:], policies[0][1:])
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


# -- issue 8 test 4: fuzz every input topic and parameter of every node -------------------------------

FUZZ_S = 8.0


def fuzz_value(rng: np.random.Generator) -> float:
    special = (math.nan, math.inf, -math.inf, 0.0, 1e308, -1e308, 5e-324)
    if rng.random() < 0.3:
        return float(rng.choice(special))
    return float(rng.normal() * 10.0 ** rng.integers(-3, 6))


def fuzz_array(rng: np.random.Generator, sizes: tuple[int, ...]) -> array:
    n = int(rng.choice(sizes)) if rng.random() < 0.7 else int(rng.integers(0, 120))
    return array("d", [fuzz_value(rng) for _ in range(n)])


def fuzz_stamp(msg, rng: np.random.Generator) -> None:
    """A header stamp: mostly a plausible one, else any int32 sec and uint32 nanosec (negative, >= 1e9)."""
    if rng.random() < 0.7:
        msg.header.stamp.sec = int(rng.integers(0, 100_000))
        msg.header.stamp.nanosec = int(rng.integers(0, 1_000_000_000))
    else:
        msg.header.stamp.sec = int(rng.integers(-2**31, 2**31))
        msg.header.stamp.nanosec = int(rng.integers(0, 2**32))
    msg.header.frame_id = str(rng.choice(["", c.WRENCH_FRAME, "x" * 300, "évil"]))


def fuzz_index(rng: np.random.Generator) -> float:
    """An index, stamp or version field: an integer now and then, else anything (NaN, inf, fractions)."""
    if rng.random() < 0.5:
        return float(rng.integers(-2, 10))
    return float(rng.choice([math.nan, math.inf, -math.inf, 2.5, -1.0, 2.0**31, 1e300, fuzz_value(rng)]))


# Where each Float64MultiArray input carries its index or stamp (the update index of an impedance
# command and of the set in force, the sample time of an FSM state row, the action's and request's
# update index, the policy's version).
INDEX_FIELD = {c.IMPEDANCE_COMMAND.name: IMPEDANCE_INDEX, c.IMPEDANCE.name: IMPEDANCE_INDEX,
               c.FSM_STATE.name: 0, c.PICE_ACTION.name: 0, c.PICE_REQUEST.name: 0, c.PICE_POLICY.name: 0}
# The sizes fuzz_array draws from most of the time: the codecs' (a request with 0, 1 or 2 sample rows).
POLICY_WIDTH = 1 + int(np.prod([size for _, size in c.POLICY_DIMS]))
FUZZ_SIZES = {c.IMPEDANCE_COMMAND.name: (IMPEDANCE_WIDTH,), c.IMPEDANCE.name: (IMPEDANCE_WIDTH,),
              c.FSM_STATE.name: (FSM_STATE_WIDTH,), c.PICE_ACTION.name: (1 + IMPEDANCE_SIZE,),
              c.PICE_POLICY.name: (POLICY_WIDTH,),
              c.PICE_REQUEST.name: tuple(REQUEST_HEAD + n * SAMPLE_WIDTH for n in range(3))}


def fuzz_message(topic: c.Topic, rng: np.random.Generator, valid_impedance: list[float]):
    """A message of ``topic`` with every field drawn: stamps, frame ids, names, array lengths and values,
    multi-array layouts, and the index fields (valid values around them now and then, so that a bad
    index is all that is wrong)."""
    msg = c.msg_type(topic.type)()
    if hasattr(msg, "header"):
        fuzz_stamp(msg, rng)
    if topic.type.endswith("JointState"):
        msg.name = [str(rng.choice([c.JOINT_NAME, "evil_joint", ""])) for _ in range(int(rng.integers(0, 3)))]
        msg.position, msg.velocity, msg.effort = (fuzz_array(rng, (0, 1, 1, 2)) for _ in range(3))
    elif topic.type.endswith("WrenchStamped"):
        for vector in (msg.wrench.force, msg.wrench.torque):
            vector.x, vector.y, vector.z = (fuzz_value(rng) for _ in range(3))
    else:  # Float64MultiArray: the topic's sizes, a random layout, an index field drawn on its own
        msg.data = fuzz_array(rng, FUZZ_SIZES[topic.name])
        if topic.name in (c.IMPEDANCE_COMMAND.name, c.IMPEDANCE.name) and len(msg.data) == IMPEDANCE_WIDTH \
                and rng.random() < 0.5:
            msg.data[:IMPEDANCE_SIZE] = array("d", valid_impedance)
        index = INDEX_FIELD[topic.name]
        if len(msg.data) > index and rng.random() < 0.7:
            msg.data[index] = fuzz_index(rng)
        if topic.name == c.PICE_REQUEST.name and len(msg.data) > REQUEST_HEAD and rng.random() < 0.5:
            for row in range(REQUEST_HEAD, len(msg.data) - SAMPLE_WIDTH + 1, SAMPLE_WIDTH):
                msg.data[row] = float(rng.integers(-1, 6))  # sample phases, some out of 0..3
        if rng.random() < 0.3:
            msg.layout.dim = [MultiArrayDimension(label=str(rng.choice(["phase", "", "x" * 100])),
                                                  size=int(rng.integers(0, 2**32)),
                                                  stride=int(rng.integers(0, 2**32)))
                              for _ in range(int(rng.integers(0, 4)))]
            msg.layout.data_offset = int(rng.integers(0, 2**32))
    return msg


def fuzz_parameter(name: str, rng: np.random.Generator):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue

    value = ParameterValue()
    kind = int(rng.integers(0, 6))
    if kind == 0:
        value.type, value.bool_value = ParameterType.PARAMETER_BOOL, bool(rng.random() < 0.5)
    elif kind == 1:
        value.type, value.integer_value = ParameterType.PARAMETER_INTEGER, int(rng.integers(-10**9, 10**9))
    elif kind == 2:
        value.type, value.double_value = ParameterType.PARAMETER_DOUBLE, fuzz_value(rng)
    elif kind == 3:
        value.type = ParameterType.PARAMETER_STRING
        value.string_value = str(rng.choice(["", "none", "load_bias", "latency", "realtime", "x" * 300]))
    elif kind == 4:
        value.type = ParameterType.PARAMETER_DOUBLE_ARRAY
        value.double_array_value = [fuzz_value(rng) for _ in range(int(rng.integers(0, 14)))]
    else:
        value.type, value.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, ["a", "b"]
    return Parameter(name=name, value=value)


def test_fuzzing_every_input_topic_and_parameter_kills_no_node_and_every_rejection_is_logged(tmp_path):
    import rclpy
    from rcl_interfaces.srv import SetParameters

    from gait_sim import plant_node
    from knee_fsm_ic import fsm_node
    from pice_tuner import policy_server_node, update_node

    domain, env = own_domain(90)
    commands = {
        c.PLANT_NODE: [str(BIN / "kneesim-plant"), "--ros-args", "-p", "mode:=realtime", "-p", "rate_hz:=200.0",
                       "-p", "wait_for_nodes:=''", "-p", "stop_on_fall:=false", "-p", "settle_s:=0.0",
                       "-p", "command_publisher:=fuzzer"],
        # The fuzzer stands in for each input's owner node, so that its messages reach the checks of
        # their fields (test_graph_attacks: those of any other node are refused before).
        c.FSM_NODE: [*FSM_IC, "-p", "sample_period_s:=0.005",
                     "-p", "sensor_publisher:=fuzzer", "-p", "impedance_publisher:=fuzzer"],
        c.UPDATE_NODE: [str(BIN / "kneesim-impedance-update")],
        c.POLICY_NODE: [str(BIN / "kneesim-policy-server"), "--ros-args", "-p", "request_publisher:=fuzzer"],
    }
    params = {c.PLANT_NODE: plant_node.PARAMS, c.FSM_NODE: fsm_node.PARAMS, c.UPDATE_NODE: update_node.PARAMS,
              c.POLICY_NODE: policy_server_node.PARAMS}
    inputs = {c.PLANT_NODE: [c.TORQUE_COMMAND],
              c.FSM_NODE: [c.JOINT_STATE, c.PYLON_WRENCH, c.IMPEDANCE_COMMAND],
              c.UPDATE_NODE: [c.IMPEDANCE, c.FSM_STATE, c.PICE_ACTION, c.PICE_POLICY],
              c.POLICY_NODE: [c.PICE_REQUEST]}
    logs = {name: tmp_path / f"{name}.log" for name in commands}
    procs = {}
    for name, argv in commands.items():
        with open(logs[name], "w") as log:
            procs[name] = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("fuzzer", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    rng = np.random.default_rng(8)
    from knee_fsm_ic.settings import load_controller_config

    valid_impedance = load_controller_config().impedance.to_set().as_array().ravel().tolist()
    refused = dict.fromkeys(commands, 0)
    sent = dict.fromkeys(commands, 0)
    try:
        pubs = {t.name: node.create_publisher(c.msg_type(t.type), t.name, c.qos_profile(t.qos))
                for ts in inputs.values() for t in ts}
        faults = []
        node.create_subscription(c.msg_type(c.FAULT.type), c.FAULT.name, faults.append,
                                 c.qos_profile(c.FAULT.qos))
        clients = {name: node.create_client(SetParameters, f"/{name}/set_parameters") for name in commands}
        end = time.monotonic() + 60
        while not all(cl.service_is_ready() for cl in clients.values()) or \
                not all(p.get_subscription_count() for p in pubs.values()):
            assert time.monotonic() < end, "the nodes did not come up"
            executor.spin_once(timeout_sec=0.1)
        futures = []
        end = time.monotonic() + FUZZ_S
        while time.monotonic() < end:
            name = list(commands)[int(rng.integers(0, len(commands)))]
            topic = inputs[name][int(rng.integers(0, len(inputs[name])))]
            msg = fuzz_message(topic, rng, valid_impedance)
            pubs[topic.name].publish(msg)
            if topic is c.JOINT_STATE and rng.random() < 0.5:  # a whole sample: its load half, same stamp
                wrench = fuzz_message(c.PYLON_WRENCH, rng, valid_impedance)
                wrench.header.stamp = msg.header.stamp
                pubs[c.PYLON_WRENCH.name].publish(wrench)
            if rng.random() < 0.1:
                names = [p.name for p in params[name]] + ["use_sim_time", "no_such_parameter"]
                request = SetParameters.Request(parameters=[fuzz_parameter(str(rng.choice(names)), rng)])
                futures.append((name, clients[name].call_async(request)))
                sent[name] += 1
            executor.spin_once(timeout_sec=0.002)
        deadline = time.monotonic() + 30
        while not all(f.done() for _, f in futures) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        for name, future in futures:
            assert future.done(), name
            refused[name] += sum(not r.successful for r in future.result().results)
        # Every node reported its rejected messages on /knee/fault, with the reason.
        reported = {decode_status(m).name for m in faults}
        for kind in ("plant/rejected_torque_command", "fsm_ic/rejected_stamp", "fsm_ic/rejected_update",
                     "impedance_update/rejected_message", "pice_policy_server/rejected_message"):
            assert kind in reported, (kind, sorted(reported))
        # No node died.
        for name, proc in procs.items():
            assert proc.poll() is None, f"{name} died:\n{logs[name].read_text()[-3000:]}"
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for name, proc in procs.items():
            try:
                rc = proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                rc = proc.wait()
            assert rc == 0, f"{name} exited with {rc}:\n{logs[name].read_text()[-3000:]}"
    text = {name: logs[name].read_text() for name in logs}
    for name in commands:
        assert "Traceback" not in text[name], text[name][-3000:]
        # Every refused parameter change was logged by the node, one line each.
        assert sent[name] > 5 and refused[name] > 0
        assert text[name].count("refused parameter change") == refused[name], (name, refused[name])
    # The topic rejections, logged (counted; per-sample ones throttled to one line a second).
    assert "rejected torque command" in text[c.PLANT_NODE]
    for what in ("rejected sample", "refused impedance update", "without a partner", "rejected stamp: ",
                 "is not an integer in 0..2147483647"):
        assert what in text[c.FSM_NODE], what
    for topic in (c.IMPEDANCE, c.FSM_STATE, c.PICE_ACTION, c.PICE_POLICY):
        assert f"malformed {topic.name} message" in text[c.UPDATE_NODE], topic.name
    assert "malformed /pice/request" in text[c.POLICY_NODE]


SIGINT_TRIALS = 8


def test_sigint_while_a_node_converts_a_backlog_of_messages_exits_cleanly(tmp_path):
    """SIGINT lands while rclpy builds Python messages: exit code 0, no traceback.

    Python's default handler raised KeyboardInterrupt inside rclpy's message
    conversion, which surfaced as an uncaught RuntimeError and exit code 1 (the
    CI failure of stop 15). A request with a long layout makes each conversion
    run long enough that, with that handler, the first trial failed in each of
    three runs.
    """
    import rclpy
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    domain, env = own_domain(90)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("flooder", context=context)
    request = Float64MultiArray(data=[0.0] * 27)  # one short of a request: logged as malformed
    request.layout.dim = [MultiArrayDimension(label="x", size=1, stride=1) for _ in range(2000)]
    try:
        pub = node.create_publisher(Float64MultiArray, c.PICE_REQUEST.name, c.qos_profile(c.PICE_REQUEST.qos))
        for trial in range(SIGINT_TRIALS):
            log_path = tmp_path / f"server{trial}.log"
            with open(log_path, "w") as log:
                proc = subprocess.Popen([str(BIN / "kneesim-policy-server"), "--ros-args", "-p",
                                         "request_publisher:=flooder"], env=env, stdout=log,
                                        stderr=subprocess.STDOUT)
            try:
                end = time.monotonic() + 60
                while pub.get_subscription_count() == 0:
                    assert time.monotonic() < end, "the policy server did not subscribe"
                    time.sleep(0.02)
                while "malformed /pice/request" not in log_path.read_text():  # it is converting them
                    assert time.monotonic() < end, "the policy server took no request"
                    pub.publish(request)
                    time.sleep(0.005)
                for _ in range(10):  # a backlog
                    pub.publish(request)
                proc.send_signal(signal.SIGINT)
                end = time.monotonic() + 30
                while proc.poll() is None and time.monotonic() < end:
                    pub.publish(request)
                rc = proc.wait(timeout=5)
            finally:
                if proc.poll() is None:
                    proc.kill()
            text = log_path.read_text()
            assert rc == 0 and "Traceback" not in text, (trial, rc, text[-3000:])
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
