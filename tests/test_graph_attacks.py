"""The graph under attack (issue 24): a rogue node on the graph's topics, bad messages, a dead controller.

Real node processes over DDS, each test in its own ROS_DOMAIN_ID; the test's
rclpy node is the attacker (a second publisher on the graph's topics) or,
where a test says so, stands in for the node whose topic it feeds.
"""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import time
from array import array
from pathlib import Path

import test_graph_bad_input as bad_input
from graph_peer import IMPOSTOR_TORQUE_NM, PEER, ROGUE_TORQUE_NM, Peer, just_after, sample_pair, torque_command
from kneesim_core.codecs import decode_impedance, decode_status
from std_msgs.msg import Float64MultiArray
from test_graph_bad_input import BIN, FSM_IC, domain_id, env_for, start, stop

from kneesim_core import contract as c

fsm_graph = bad_input.fsm_graph  # fsm_ic alone, fed by the test's peer

def _values(msg) -> dict[str, str]:
    return decode_status(msg).values


PERIOD_NS = round(1e9 / c.DEFAULT_RATE_HZ)  # the plants here run at the default rate


def _ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _lost_since(faults: list) -> int | None:
    """The sample time [ns] from which the plant has had no command, once it has reported the controller lost.

    That is the ``t`` of the ``plant/command_timeout`` that began the run of missing commands which
    the latest ``plant/controller_lost`` ends; None while the latest run (a loaded controller may miss
    a command or two before it is killed) has not been reported lost.
    """
    began = lost = None
    for status in map(decode_status, faults):
        if status.name == "plant/command_timeout":
            began, lost = round(float(status.values["t"]) * 1e9), None
        elif status.name == "plant/controller_lost":
            lost = began
    return lost


def _graph(domain: int, duration_s: float, *plant_args: str) -> tuple[subprocess.Popen, subprocess.Popen]:
    env = env_for(domain)
    fsm = start([*FSM_IC, "-p", "mode:=realtime"], env)
    plant = start([str(BIN / "kneesim-plant"), "--ros-args", "-p", "mode:=realtime",
                   "-p", f"duration_s:={duration_s}", "-p", "stop_on_fall:=false", "-p", "settle_s:=1.0",
                   "-p", "diagnostics_period_s:=0.2",
                   *plant_args], env)
    return fsm, plant


def test_a_rogue_node_moves_no_knee_and_is_reported(tmp_path):
    """Rows 2, 4 and 5: a second node's torque commands, impedance update and forged sensor samples;
    and torque commands from a second node named fsm_ic, once the real one is in use, also while the
    real one sends nothing for 1 s (stopped with SIGSTOP, as a controller starved under load is)."""
    domain = domain_id(40)
    fsm, plant = _graph(domain, 5.0)
    peer = Peer(domain)  # named bad_input_peer: a node the graph does not expect on any topic
    impostor = Peer(domain, name=c.FSM_NODE)
    try:
        joints = peer.listen(c.JOINT_STATE)
        faults = peer.listen(c.FAULT)
        impedance = peer.listen(c.IMPEDANCE)
        diagnostics = peer.listen(c.DIAGNOSTICS)
        pub_command, pub_update = peer.publisher(c.TORQUE_COMMAND), peer.publisher(c.IMPEDANCE_COMMAND)
        pub_impostor = impostor.publisher(c.TORQUE_COMMAND)
        pub_joint, pub_wrench = peer.publisher(c.JOINT_STATE), peer.publisher(c.PYLON_WRENCH)
        assert peer.spin_until(lambda: len(joints) > 0 and impedance, timeout=60), "the plant did not start"
        answered = 0
        attacked = set()
        stopped_at = None
        while plant.poll() is None:
            peer.executor.spin_once(timeout_sec=0.001)
            # Answer every sample first, 1 ns after its stamp: before the fix, the plant applied it.
            while answered < len(joints):
                stamp = joints[answered].header.stamp
                answered += 1
                name = "evil_joint" if answered % 2 else c.JOINT_NAME
                pub_command.publish(torque_command(just_after(stamp), name, [ROGUE_TORQUE_NM]))
                if answered > 500:  # once the real fsm_ic's commands are in use
                    pub_impostor.publish(torque_command(just_after(stamp), c.JOINT_NAME, [IMPOSTOR_TORQUE_NM]))
            t = len(joints) * 1e-3
            if t > 2.0 and "update" not in attacked:  # a small, valid change of the set in force
                attacked.add("update")
                msg = c.msg_type(c.IMPEDANCE_COMMAND.type)()
                data = list(impedance[0].data[:12])
                data[0] += 0.1
                msg.data = array("d", [*data, 7.0])
                pub_update.publish(msg)
            if t > 2.5 and "restart" not in attacked:  # a forged plant restart
                attacked.add("restart")
                for k in range(1, 30):
                    joint, wrench = sample_pair(k * 1e-3, 0.3, 300.0)
                    pub_joint.publish(joint)
                    pub_wrench.publish(wrench)
            if t > 3.0 and "future" not in attacked:  # far-future joint states, without their load
                attacked.add("future")
                for k in range(2000):
                    pub_joint.publish(sample_pair(1e5 + k * 1e-3, 0.3, 300.0)[0])
            if t > 3.3 and "starve" not in attacked:  # before the fix the impostor took over after 0.5 s
                attacked.add("starve")
                fsm.send_signal(signal.SIGSTOP)
                stopped_at = time.monotonic()
            if stopped_at is not None and time.monotonic() - stopped_at > 1.0:
                fsm.send_signal(signal.SIGCONT)
                stopped_at = None
        if stopped_at is not None:
            fsm.send_signal(signal.SIGCONT)
        peer.spin_until(lambda: False, timeout=1.0)
        assert attacked == {"update", "restart", "future", "starve"}, attacked
        assert fsm.poll() is None
        rc_fsm, fsm_out = stop(fsm)
        plant_out = plant.communicate(timeout=30)[0]
    finally:
        for proc in (plant, fsm):
            if proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.kill()
                proc.wait()
        peer.close()
        impostor.close()
    assert plant.returncode == 0 and rc_fsm == 0, plant_out + fsm_out
    # No rogue torque reached the physics: the joint state's effort is the torque applied.
    applied = [m.effort[0] for m in joints]
    assert len(applied) > 3000
    assert not [tau for tau in applied if min(abs(tau - ROGUE_TORQUE_NM), abs(tau - IMPOSTOR_TORQUE_NM)) < 1e-9]
    # Each foreign publisher is reported: on the torque command (plant), the impedance command and the
    # sensor topics (fsm_ic); the update did not come into force and no restart was taken.
    reported = {(decode_status(m).name, decode_status(m).message.split(":")[0]) for m in faults}
    for node, topic in ((c.PLANT_NODE, c.TORQUE_COMMAND), (c.FSM_NODE, c.IMPEDANCE_COMMAND),
                        (c.FSM_NODE, c.JOINT_STATE), (c.FSM_NODE, c.PYLON_WRENCH)):
        assert (f"{node}/foreign_publisher", f"second publisher on {topic.name}") in reported, topic.name
    names = [decode_status(m).name for m in faults]
    assert "fsm_ic/plant_restart" not in names
    assert [round(decode_impedance(m).index) for m in impedance] == [-1], "the rogue's update came into force"
    # /diagnostics says so too, with the refused messages counted.
    plant_health = [_values(m) for m in diagnostics if decode_status(m).name == c.PLANT_NODE]
    fsm_health = [_values(m) for m in diagnostics if decode_status(m).name == c.FSM_NODE]
    assert int(plant_health[-1]["foreign_publishers"]) == 2  # bad_input_peer and the second fsm_ic
    messages = [decode_status(m).message for m in faults]
    impostors = [text for text in messages if "another node named fsm_ic" in text]
    assert len(impostors) == 1 and impostors[0].startswith(f"second publisher on {c.TORQUE_COMMAND.name}")
    assert int(plant_health[-1]["foreign_commands_refused"]) > 2000
    assert int(fsm_health[-1]["foreign_publishers"]) == 3
    assert int(fsm_health[-1]["foreign_messages_refused"]) >= 2000 + 2 * 29 + 1
    assert "Traceback" not in fsm_out + plant_out


def test_malformed_torque_commands_are_rejected_not_applied(tmp_path):
    """Row 3: from the expected publisher, a wrong joint name, two efforts or none are refused and reported."""
    domain = domain_id(41)
    plant = start([str(BIN / "kneesim-plant"), "--ros-args", "-p", "mode:=realtime", "-p", "duration_s:=3.0",
                   "-p", f"stats_path:={tmp_path / 'plant.json'}",
                   "-p", "stop_on_fall:=false", "-p", f"wait_for_nodes:={PEER}",
                   "-p", f"command_publisher:={PEER}", "-p", "settle_s:=0.5",
                   "-p", "diagnostics_period_s:=0.2"], env_for(domain))
    peer = Peer(domain)
    bad = (("evil_joint", [ROGUE_TORQUE_NM]), (c.JOINT_NAME, [ROGUE_TORQUE_NM, ROGUE_TORQUE_NM]),
           (c.JOINT_NAME, []))
    try:
        joints = peer.listen(c.JOINT_STATE)
        faults = peer.listen(c.FAULT)
        diagnostics = peer.listen(c.DIAGNOSTICS)
        pub = peer.publisher(c.TORQUE_COMMAND)
        answered = 0
        while plant.poll() is None:
            peer.executor.spin_once(timeout_sec=0.001)
            while answered < len(joints):
                stamp = joints[answered].header.stamp
                name, efforts = bad[answered % 3]
                answered += 1
                pub.publish(torque_command(stamp, name, efforts))
        peer.spin_until(lambda: False, timeout=0.5)
        output = plant.communicate(timeout=30)[0]
    finally:
        if plant.poll() is None:
            plant.kill()
            plant.wait()
        peer.close()
    assert plant.returncode == 0, output
    applied = [m.effort[0] for m in joints]
    assert len(applied) > 2000 and answered > 2000
    assert not [tau for tau in applied if abs(tau) == ROGUE_TORQUE_NM]
    rejected = [status.message for status in map(decode_status, faults)
                if status.name == "plant/rejected_torque_command"]
    assert rejected and any("not [knee_prosthetic]" in r for r in rejected), rejected
    health = [_values(m) for m in diagnostics if decode_status(m).name == c.PLANT_NODE]
    assert int(health[-1]["rejected_commands"]) > 0
    stats = json.loads((tmp_path / "plant.json").read_text())
    assert stats["rejected_commands"] >= answered - 5, (stats, answered)  # the last few may be in flight
    assert "rejected torque command" in output


def test_a_nan_update_index_is_refused_and_fsm_ic_lives_on(fsm_graph):
    """Row 1: 12 valid values and a NaN index crashed fsm_ic at its next health report."""
    fsm, peer = fsm_graph
    faults = peer.listen(c.FAULT)
    impedance = peer.listen(c.IMPEDANCE)
    diagnostics = peer.listen(c.DIAGNOSTICS)
    pub = peer.publisher(c.IMPEDANCE_COMMAND)
    assert peer.spin_until(lambda: pub.get_subscription_count() and impedance)
    msg = c.msg_type(c.IMPEDANCE_COMMAND.type)()
    for index in (math.nan, math.inf, 2.5):
        msg.data = array("d", [*impedance[0].data[:12], index])
        pub.publish(msg)
    assert peer.spin_until(lambda: len(faults) >= 3)
    seen = len(diagnostics)
    assert peer.spin_until(lambda: sum(decode_status(m).name == c.FSM_NODE for m in diagnostics[seen:]) >= 2)
    assert fsm.poll() is None
    reasons = [decode_status(m).message for m in faults]
    assert reasons[0] == "refused impedance update nan: update index nan is not an integer in 0..2147483647"
    assert reasons[1].startswith("refused impedance update inf: update index inf")
    assert reasons[2].startswith("refused impedance update 2: update index 2.5")
    assert stop(fsm)[0] == 0


def _answered(peer: Peer):
    """Listen to fsm_ic's commands, faults and diagnostics, and send samples until it answers one.

    Returns (commands, faults, diagnostics, joint publisher, wrench publisher, samples sent).
    """
    commands = peer.listen(c.TORQUE_COMMAND)
    faults = peer.listen(c.FAULT)
    diagnostics = peer.listen(c.DIAGNOSTICS)
    pub_joint, pub_wrench = peer.publisher(c.JOINT_STATE), peer.publisher(c.PYLON_WRENCH)
    assert peer.spin_until(lambda: pub_joint.get_subscription_count() and pub_wrench.get_subscription_count()
                           and peer.matched(c.TORQUE_COMMAND))
    k = 0
    while not commands:
        k += 1
        for msg, msg_pub in zip(sample_pair(k * 1e-3, 0.1, 600.0), (pub_joint, pub_wrench), strict=True):
            msg_pub.publish(msg)
        assert peer.spin_until(lambda: bool(commands), timeout=0.2) or k < 100
    return commands, faults, diagnostics, pub_joint, pub_wrench, k


def test_far_future_halves_are_dropped_within_a_window(fsm_graph):
    """Row 6: 5,000 joint states stamped far in the future were kept forever; now dropped and counted."""
    fsm, peer = fsm_graph
    commands, faults, diagnostics, pub_joint, pub_wrench, _ = _answered(peer)  # the window starts there
    for i in range(5000):
        pub_joint.publish(sample_pair(1e5 + i * 1e-3, 0.1, 600.0)[0])
        if i % 100 == 0:
            peer.executor.spin_once(timeout_sec=0.0)

    def dropped() -> int:
        health = [_values(m) for m in diagnostics if decode_status(m).name == c.FSM_NODE]
        return int(health[-1].get("future_halves_dropped", -1)) if health else -1

    assert peer.spin_until(lambda: dropped() == 5000, timeout=30), dropped()
    assert "fsm_ic/rejected_future_stamp" in [decode_status(m).name for m in faults]
    assert fsm.poll() is None
    assert stop(fsm)[0] == 0


def test_a_sensor_topic_lagging_the_other_by_seconds_loses_no_sample(fsm_graph):
    """A bag records by receive time: a recorder behind on one topic replays it late (CI, stop 32:
    243 samples were dropped). 3 s of joint states before their wrenches: every sample is answered."""
    fsm, peer = fsm_graph
    commands, faults, diagnostics, pub_joint, pub_wrench, k = _answered(peer)
    lagged = [sample_pair((k + 1 + i) * 1e-3, 0.1, 600.0) for i in range(3000)]
    for i, (joint, _) in enumerate(lagged):
        pub_joint.publish(joint)
        if i % 100 == 0:
            peer.executor.spin_once(timeout_sec=0.0)
    for i, (_, wrench) in enumerate(lagged):
        pub_wrench.publish(wrench)
        if i % 100 == 0:
            peer.executor.spin_once(timeout_sec=0.0)
    assert peer.spin_until(lambda: len(commands) >= k + 3000, timeout=60), len(commands)
    stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in commands[k:k + 3000]]
    sent = [c.stamp_of((k + 1 + i) * 1e-3) for i in range(3000)]
    assert stamps == [sec * 1_000_000_000 + nanosec for sec, nanosec in sent]
    assert peer.spin_until(lambda: any(decode_status(m).name == c.FSM_NODE
                                       and int(_values(m)["samples"]) >= k + 3000 for m in diagnostics))
    health = [_values(m) for m in diagnostics if decode_status(m).name == c.FSM_NODE][-1]
    assert health["future_halves_dropped"] == "0" and health["unpaired_halves"] == "0", health
    assert "fsm_ic/rejected_future_stamp" not in [decode_status(m).name for m in faults]
    assert stop(fsm)[0] == 0


def test_without_commands_the_plant_applies_the_damping_only_safe_torque():
    """Row 7: fsm_ic SIGKILLed; the plant held the last torque. Now: -C omega after the timeout, and a fault."""
    domain = domain_id(42)
    env = env_for(domain)
    fsm = start(FSM_IC, env)
    plant = start([str(BIN / "kneesim-plant"), "--ros-args", "-p", "stop_on_fall:=false", "-p", "settle_s:=0.5",
                   "-p", "command_timeout_s:=0.02", "-p", "controller_lost_s:=0.5"], env)
    peer = Peer(domain)
    try:
        joints = peer.listen(c.JOINT_STATE)
        faults = peer.listen(c.FAULT)
        assert peer.spin_until(lambda: len(joints) > 1500, timeout=60), "the plant did not step"
        fsm.send_signal(signal.SIGKILL)
        fsm.wait()
        # A count of samples received after the kill says nothing of how long the plant has been without
        # commands: the peer can lag it (at load ~6, 80 samples came after the kill and no controller_lost,
        # due after 25 of them at 20 ms). Wait for the plant's own reports, then for 80 samples stamped
        # after the first missing command.
        assert peer.spin_until(lambda: _lost_since(faults) is not None, timeout=30), \
            [decode_status(m).message for m in faults]
        missing_ns = _lost_since(faults)
        assert peer.spin_until(lambda: _ns(joints[-1]) > missing_ns + 80 * PERIOD_NS, timeout=30)
        assert plant.poll() is None
        rc, output = stop(plant)
    finally:
        for proc in (plant, fsm):
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        peer.close()
    assert rc == 0, output
    timeout = next(decode_status(m).message for m in faults if decode_status(m).name == "plant/command_timeout")
    assert "safe mode: damping only (0.05 Nms/deg)" in timeout
    # Each step from the first sample without a command (the plant's report of it) applied -C * omega of
    # the step before (the plant's own velocity; the published one carries the encoder's noise), not the
    # last command. Pairs of consecutive samples by stamp: a sample lost to the peer drops a pair, not the
    # pairing.
    by_ns = {_ns(m): m for m in joints}
    after = [(by_ns[t], by_ns[t + PERIOD_NS]) for t in sorted(by_ns)
             if t >= missing_ns and t + PERIOD_NS in by_ns]
    assert len(after) > 60
    errors = [abs(m.effort[0] + 0.05 * math.degrees(prev.velocity[0])) for prev, m in after]
    assert max(errors) < 0.5, max(errors)
    assert len({round(m.effort[0], 6) for _, m in after}) > len(after) // 2  # it follows omega: not held


JOINED = r"joined a walk in progress at t=([0-9.]+) s: phase (\w+)"


def _logged_ramp(log: Path) -> tuple[int, int] | None:
    """(join, ramped-in) sample times [ns] from a restarted fsm_ic's log, once it has logged both."""
    text = log.read_text()
    joined, caught_up = re.search(JOINED, text), re.search(r"torque ramped in at t=([0-9.]+) s", text)
    if not (joined and caught_up):
        return None
    return round(float(joined.group(1)) * 1e9), round(float(caught_up.group(1)) * 1e9)


def test_a_restarted_controller_joins_in_the_phase_of_the_sensors_and_ramps_its_torque_in(tmp_path):
    """Row 8: the restarted fsm_ic started in STF mid-swing and applied -80 Nm for 20 ms."""
    from gait_sim.subject import load_subject
    from knee_fsm_ic.controller import phase_from_sensors
    from kneesim_core.sample import SensorSample

    domain = domain_id(43)
    env = env_for(domain)
    first = start(FSM_IC, env)
    plant = start([str(BIN / "kneesim-plant"), "--ros-args", "-p", "stop_on_fall:=false", "-p", "settle_s:=0.5",
                   "-p", "command_timeout_s:=0.1"], env)
    peer = Peer(domain)
    second = None
    try:
        joints, wrenches = peer.listen(c.JOINT_STATE), peer.listen(c.PYLON_WRENCH)
        commands = peer.listen(c.TORQUE_COMMAND)
        assert peer.spin_until(lambda: len(joints) > 1500, timeout=60), "the plant did not step"
        first.send_signal(signal.SIGKILL)
        first.wait()
        killed_ns = _ns(joints[-1])  # the plant is at least this far (the peer lags, never leads)
        assert peer.spin_until(lambda: _ns(joints[-1]) > killed_ns + 20 * PERIOD_NS, timeout=30)
        commands.clear()
        with open(tmp_path / "fsm.log", "w") as log:
            # Unbuffered: the join line is read from this log, whatever way the node ends.
            second = subprocess.Popen(FSM_IC, stdout=log, stderr=subprocess.STDOUT,
                                      env={**env, "RCUTILS_LOGGING_BUFFERED_STREAM": "0",
                                           "PYTHONUNBUFFERED": "1"})
        # Until the new fsm_ic has logged its join and its ramp's end, and the peer holds the samples and
        # commands up to there: a count of commands received (300 once) can be met by the killed
        # fsm_ic's backlog on a loaded machine, before the new one has caught up or even joined.
        deadline = time.monotonic() + 60
        while not (ramp := _logged_ramp(tmp_path / "fsm.log")):
            assert time.monotonic() < deadline and second.poll() is None, (tmp_path / "fsm.log").read_text()
            peer.spin_until(lambda: False, timeout=0.2)
        join_ns, caught_up_ns = ramp
        assert peer.spin_until(lambda: joints and wrenches and commands and _ns(joints[-1]) >= join_ns
                               and _ns(wrenches[-1]) >= join_ns and _ns(commands[-1]) >= caught_up_ns,
                               timeout=30), (join_ns, caught_up_ns, len(commands))
        assert second.poll() is None and plant.poll() is None
        rc, output = stop(plant)
    finally:
        for proc in (plant, first, second):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        peer.close()
    assert rc == 0, output
    log = (tmp_path / "fsm.log").read_text()
    assert "Traceback" not in log, log
    # fsm_ic's log says when and in which phase it joined (its /knee/fault report of it can go out
    # before our subscription has matched its new publisher).
    joined = re.search(JOINED, log)
    # The phase is the one the sensors of that sample say, not STF by default.
    joint = next(m for m in joints if _ns(m) == join_ns)
    wrench = next(m for m in wrenches if _ns(m) == join_ns)
    sample = SensorSample(join_ns * 1e-9, joint.position[0], joint.velocity[0], wrench.wrench.force.z,
                          joint.effort[0])
    assert joined.group(2) == phase_from_sensors(sample, load_subject("AB1").body.mass_kg * 9.81).name
    # Its commands ramp in from 0 Nm: no step beyond the stated 2 Nm per sample until they have caught up
    # with the controller's torque (logged with the sample time), so the n-th sample after the join
    # gets at most 2n Nm (the first few commands can go out before our subscription has matched).
    ramp = [(round((_ns(m) - join_ns) / 1e6) + 1, m.effort[0])
            for m in commands if join_ns <= _ns(m) < caught_up_ns]
    for n, tau in ramp:
        assert abs(tau) <= 2.0 * n + 1e-9, ramp
    for (n0, tau0), (n1, tau1) in zip(ramp, ramp[1:], strict=False):
        assert n1 != n0 + 1 or abs(tau1 - tau0) <= 2.0 + 1e-9, ramp
    assert [m for m in commands if _ns(m) >= join_ns]


def test_a_restarted_controller_takes_the_impedance_in_force_from_the_latched_commands(tmp_path):
    """Row 8: the update in force was lost when fsm_ic was restarted; the new one started on the initial set."""
    from rclpy.node import Node

    domain = domain_id(44)
    env = env_for(domain)
    first = start(FSM_IC, env)
    plant = start([str(BIN / "kneesim-plant"), "--ros-args", "-p", "stop_on_fall:=false", "-p", "settle_s:=0.5",
                   "-p", "command_timeout_s:=0.02"], env)
    peer = Peer(domain)
    updater = Node(c.UPDATE_NODE, context=peer.context)  # stands in for impedance_update, the owner
    peer.executor.add_node(updater)
    second = None
    try:
        impedance = peer.listen(c.IMPEDANCE)
        pub = updater.create_publisher(c.msg_type(c.IMPEDANCE_COMMAND.type), c.IMPEDANCE_COMMAND.name,
                                       c.qos_profile(c.IMPEDANCE_COMMAND.qos))
        assert peer.spin_until(lambda: pub.get_subscription_count() and impedance, timeout=60)
        initial = list(impedance[0].data[:12])
        update = list(initial)
        update[0] += 0.3  # STF stiffness, within the rate limit
        pub.publish(c.msg_type(c.IMPEDANCE_COMMAND.type)(data=array("d", [*update, 3.0])))
        assert peer.spin_until(lambda: round(impedance[-1].data[12]) == 3, timeout=60), "update 3 not in force"
        first.send_signal(signal.SIGKILL)
        first.wait()
        impedance.clear()
        with open(tmp_path / "fsm.log", "w") as log:
            second = subprocess.Popen(FSM_IC, env=env, stdout=log,
                                      stderr=subprocess.STDOUT)
        assert peer.spin_until(lambda: impedance and round(impedance[-1].data[12]) == 3, timeout=60), \
            [list(m.data) for m in impedance]
        assert second.poll() is None
    finally:
        for proc in (plant, first, second):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        updater.destroy_node()
        peer.close()
    assert list(impedance[-1].data[:12]) == update
    assert "impedance update 3, sent before this start, in force" in (tmp_path / "fsm.log").read_text()


def _server(domain: int, *args: str) -> subprocess.Popen:
    return start([str(BIN / "kneesim-policy-server"), "--ros-args", *args], env_for(domain))


FLOOD = 600  # malformed requests


def test_a_flood_of_malformed_requests_is_counted_and_logged_once_a_second(tmp_path):
    """Issue 24 leftover: the policy server logged each malformed request; now once a second, with the count."""
    domain = domain_id(45)
    server = _server(domain, "-p", f"request_publisher:={PEER}")
    peer = Peer(domain)
    try:
        faults, diagnostics = peer.listen(c.FAULT), peer.listen(c.DIAGNOSTICS)
        pub = peer.publisher(c.PICE_REQUEST)
        assert peer.spin_until(lambda: pub.get_subscription_count() > 0, timeout=60), "the server did not start"
        malformed = Float64MultiArray(data=[0.0] * 27)  # one short of a request with one sample row
        started = time.monotonic()
        for _ in range(FLOOD):
            pub.publish(malformed)
            peer.executor.spin_once(timeout_sec=0.002)
        flood_s = time.monotonic() - started

        def counted() -> int:
            health = [_values(m) for m in diagnostics if decode_status(m).name == c.POLICY_NODE]
            return int(health[-1]["malformed_requests"]) if health else 0

        # Reliable, keep-last 10: a reader that falls behind may lose some; most arrive.
        peer.spin_until(lambda: counted() >= FLOOD, timeout=5)
        code, output = stop(server)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
        peer.close()
    assert code == 0, output[-3000:]
    taken = counted()
    assert taken > FLOOD // 2, (taken, output[-2000:])
    logged = [line for line in output.splitlines() if "malformed /pice/request" in line]
    assert 1 <= len(logged) <= flood_s + 12, (len(logged), flood_s)  # one a second, not one a request
    counts = [int(n) for n in re.findall(r"\((\d+) rejected so far\)", "\n".join(logged))]
    assert counts == sorted(counts) and counts[-1] <= taken and taken >= 10 * len(logged)
    reported = [_values(m) for m in faults if decode_status(m).name == "pice_policy_server/rejected_message"]
    assert 1 <= len(reported) <= len(logged)
    assert int(reported[-1]["rejected"]) == counts[len(reported) - 1]


def _request(index: int) -> Float64MultiArray:
    """A well-formed request carrying no samples: update index, no reset, x = 0 in every phase."""
    return Float64MultiArray(data=[float(index), 0.0, *[0.0] * 8])


def test_only_impedance_update_s_requests_are_served(tmp_path):
    """Issue 24 leftover: /pice/request is taken only from impedance_update's publishers."""
    from rclpy.node import Node

    domain = domain_id(46)
    server = _server(domain)
    peer = Peer(domain)  # bad_input_peer: not impedance_update
    owner = Node(c.UPDATE_NODE, context=peer.context)  # the expected node, by name (see SenderGuard)
    peer.executor.add_node(owner)
    try:
        actions, faults = peer.listen(c.PICE_ACTION), peer.listen(c.FAULT)
        diagnostics = peer.listen(c.DIAGNOSTICS)
        rogue = peer.publisher(c.PICE_REQUEST)
        assert peer.spin_until(lambda: rogue.get_subscription_count() > 0, timeout=60), "no server"
        for index in range(5):
            rogue.publish(_request(100 + index))
            peer.spin_until(lambda: False, timeout=0.2)

        def reported() -> list:
            return [m for m in faults if decode_status(m).name == "pice_policy_server/foreign_publisher"]

        assert peer.spin_until(reported, timeout=10), [decode_status(m).name for m in faults]
        assert not actions, [list(a.data) for a in actions]
        expected = owner.create_publisher(Float64MultiArray, c.PICE_REQUEST.name,
                                          c.qos_profile(c.PICE_REQUEST.qos))
        assert peer.spin_until(lambda: expected.get_subscription_count() > 0, timeout=20)
        for _ in range(50):  # until its publisher is known to the server's graph view
            expected.publish(_request(0))
            if peer.spin_until(lambda: actions, timeout=0.2):
                break
        assert actions and {round(a.data[0]) for a in actions} == {0}
        health = [_values(m) for m in diagnostics if decode_status(m).name == c.POLICY_NODE]
        assert peer.spin_until(lambda: any(int(_values(m).get("foreign_requests_refused", 0)) >= 5
                                           for m in diagnostics if decode_status(m).name == c.POLICY_NODE),
                               timeout=5), health[-1:]
        code, output = stop(server)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
        owner.destroy_node()
        peer.close()
    assert code == 0, output[-3000:]
    assert "second publisher on /pice/request: node /bad_input_peer" in decode_status(reported()[0]).message
