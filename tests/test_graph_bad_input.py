"""Bad input to the graph's nodes: a clear logged error or a counted rejection, never a crash (issue 5, test 5).

Real node processes over DDS, each test in its own ROS_DOMAIN_ID; the test
talks to them through its own rclpy context.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from array import array
from pathlib import Path

import pytest
from gait_sim.subject import body_weight_n, load_subject
from graph_peer import PEER, Peer, sample_pair
from kneesim_core.codecs import decode_status
from kneesim_core.node_support import EXIT_BAD_PARAMETERS
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from kneesim_core import contract as c

BIN = Path(sys.executable).parent
# fsm_ic has no body weight of its own: it needs the subject's, as the launchers pass it
# (kneesim.ros_tools.launch.graph_definition). More -p or --params-file arguments may follow.
BODY_WEIGHT = f"body_weight_n:={body_weight_n(load_subject('AB1'))!r}"
FSM_IC = [str(BIN / "kneesim-fsm-ic"), "--ros-args", "-p", BODY_WEIGHT]


def domain_id(offset: int) -> int:
    return 1 + (os.getpid() * 3 + 50 + offset) % 100


def env_for(domain: int) -> dict[str, str]:
    return {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def start(argv: list[str], env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def stop(process: subprocess.Popen) -> tuple[int, str]:
    process.send_signal(signal.SIGINT)
    output, _ = process.communicate(timeout=30)
    return process.returncode, output


@pytest.fixture
def fsm_graph():
    domain = domain_id(0)
    # The test's peer stands in for the plant and the update node: fsm_ic takes their topics from it.
    fsm = start([*FSM_IC, "-p", f"sensor_publisher:={PEER}", "-p", f"impedance_publisher:={PEER}"],
                env_for(domain))
    peer = Peer(domain)
    yield fsm, peer
    if fsm.poll() is None:
        fsm.kill()
        fsm.wait()
    peer.close()


def test_nan_joint_states_are_rejected_counted_and_answered(fsm_graph):
    fsm, peer = fsm_graph
    commands = peer.listen(c.TORQUE_COMMAND)
    faults = peer.listen(c.FAULT)
    pub_joint, pub_wrench = peer.publisher(c.JOINT_STATE), peer.publisher(c.PYLON_WRENCH)
    assert peer.spin_until(lambda: pub_joint.get_subscription_count() and pub_wrench.get_subscription_count()
                           and peer.matched(c.TORQUE_COMMAND) and peer.matched(c.FAULT))
    # Handshake: valid samples until fsm_ic answers, so that none of the test's samples is
    # sent before both ends of every topic are matched.
    k = 0
    while not commands:
        k += 1
        joint, wrench = sample_pair(k * 1e-3, 0.1, 600.0)
        pub_joint.publish(joint)
        pub_wrench.publish(wrench)
        assert peer.spin_until(lambda: bool(commands), timeout=0.2) or k < 100
    peer.spin_until(lambda: False, timeout=0.3)
    commands.clear()
    angles = [0.1] * 20 + [math.nan] * 50 + [0.1] * 20  # a run of 50 bad samples, more than the hold
    for i, angle in enumerate(angles):
        joint, wrench = sample_pair((k + 1 + i) * 1e-3, angle, 600.0)
        pub_joint.publish(joint)
        pub_wrench.publish(wrench)
        peer.executor.spin_once(timeout_sec=0.0)
    assert peer.spin_until(lambda: len(commands) == len(angles)), len(commands)
    torques = [m.effort[0] for m in commands]
    assert all(math.isfinite(tau) for tau in torques)
    assert torques[70 - 1] == 0.0  # beyond the hold of 20 rejected samples: motor off
    names = [decode_status(m).name for m in faults]
    assert names.count("fsm_ic/rejected_sample") == 1  # one report per run of bad samples
    assert "fsm_ic/sensor" in names  # the controller's own fault: torque set to 0 Nm
    assert fsm.poll() is None
    rc, output = stop(fsm)
    assert rc == 0
    assert f"rejected sample t={(k + 21) * 1e-3:.3f} s: angle nan" in output


def test_out_of_range_and_malformed_impedance_commands_are_refused_with_a_reason(fsm_graph):
    fsm, peer = fsm_graph
    faults = peer.listen(c.FAULT)
    impedance = peer.listen(c.IMPEDANCE)
    pub = peer.publisher(c.IMPEDANCE_COMMAND)
    assert peer.spin_until(lambda: pub.get_subscription_count() and impedance)
    initial = list(impedance[0].data)
    msg = c.msg_type(c.IMPEDANCE_COMMAND.type)()
    too_stiff = initial[:12]
    too_stiff[3] = 50.0  # STE stiffness far above the 10 Nm/deg bound
    msg.data = array("d", too_stiff + [0.0])
    pub.publish(msg)
    msg.data = array("d", [1.0, 2.0, 3.0])  # malformed: not 4 x 3 + index
    pub.publish(msg)
    msg.data = array("d", initial[:12] + [2.0])  # valid: queued for the next heel strike
    pub.publish(msg)
    assert peer.spin_until(lambda: len(faults) >= 2)
    peer.spin_until(lambda: False, timeout=1.0)
    reasons = [decode_status(m).message for m in faults]
    assert reasons[0] == "refused impedance update 0: STE: stiffness 50 outside [0, 10]"
    assert reasons[1].startswith("refused impedance update nan: expected 13 values")
    assert len(reasons) == 2 and fsm.poll() is None
    assert len(impedance) == 1 and list(impedance[0].data) == initial  # the set in force did not change
    rc, output = stop(fsm)
    assert rc == 0
    assert "refused impedance update 0: STE: stiffness 50 outside [0, 10]" in output
    assert "impedance update 2 queued for the next heel strike" in output


@pytest.mark.parametrize(("script", "content", "message"), [
    ("kneesim-plant", "plant:\n  ros__parameters:\n    rate_hz: [1000\n",
     "bad ROS arguments or parameter file"),
    ("kneesim-plant", "plant:\n  ros__parameters:\n    rate_hz: 1.0e6\n", "parameter rate_hz"),
    ("kneesim-plant", "plant:\n  ros__parameters:\n    mode: sideways\n",
     "parameter mode: 'sideways' is not one of lockstep, realtime"),
    ("kneesim-plant", "plant:\n  ros__parameters:\n    seed: zero\n", "parameter seed"),
    ("kneesim-fsm-ic", "fsm_ic:\n  ros__parameters:\n    body_weight_n: 735.75\n"
     "    controller_config: /nonexistent.yaml\n", "/nonexistent.yaml: cannot read"),
    ("kneesim-fsm-ic", "fsm_ic:\n  ros__parameters:\n    body_weight_n: 735.75\n"
     "    initial_impedance: [1.0, 2.0]\n", "initial_impedance: 12 values needed"),
    ("kneesim-fsm-ic", "fsm_ic:\n  ros__parameters:\n    mode: lockstep\n",
     "parameter body_weight_n: required, not set"),
    ("kneesim-fsm-ic", "fsm_ic:\n  ros__parameters:\n    body_weight_n: 5.0\n", "parameter body_weight_n"),
    ("kneesim-impedance-update", "impedance_update:\n  ros__parameters:\n    task: moonwalk\n",
     "parameter task"),
    ("kneesim-policy-server", "pice_policy_server:\n  ros__parameters:\n    initial_policy: /nonexistent.npz\n",
     "policies:"),
])
def test_bad_parameter_files_stop_the_node_at_start_with_a_clear_error(tmp_path, script, content, message):
    params = tmp_path / "params.yaml"
    params.write_text(content)
    result = subprocess.run([str(BIN / script), "--ros-args", "--params-file", str(params)],
                            env=env_for(domain_id(1)), capture_output=True, text=True, timeout=60)
    assert result.returncode == EXIT_BAD_PARAMETERS, result.stdout + result.stderr
    assert message in result.stderr
    assert "Traceback" not in result.stderr


def test_runtime_parameter_changes_are_checked(tmp_path):
    domain = domain_id(2)
    plant = start([str(BIN / "kneesim-plant"), "--ros-args", "-p", "wait_for_nodes:=''",
                   "-p", "mode:=realtime", "-p", "stop_on_fall:=false"], env_for(domain))
    peer = Peer(domain)
    try:
        client = peer.node.create_client(SetParameters, f"/{c.PLANT_NODE}/set_parameters")
        assert peer.spin_until(client.service_is_ready)

        def set_parameter(name: str, value: ParameterValue):
            future = client.call_async(SetParameters.Request(parameters=[Parameter(name=name, value=value)]))
            assert peer.spin_until(future.done)
            return future.result().results[0]

        double = ParameterType.PARAMETER_DOUBLE
        bad = set_parameter("command_timeout_s", ParameterValue(type=double, double_value=-1.0))
        assert not bad.successful and "out of range" in bad.reason.lower()
        text = ParameterType.PARAMETER_STRING
        locked = set_parameter("subject", ParameterValue(type=text, string_value="TF1"))
        assert not locked.successful and "read-only" in locked.reason
        good = set_parameter("command_timeout_s", ParameterValue(type=double, double_value=1.0))
        assert good.successful
        assert plant.poll() is None
    finally:
        rc, output = stop(plant)
        peer.close()
    assert rc == 0, output


def test_supervisor_reports_a_dead_node_and_stops_the_others(capfd):
    from kneesim.ros_tools.launch import NodeProcess, Supervisor

    sleeper = [sys.executable, "-c", "import time\nwhile True: time.sleep(0.1)"]
    crasher = [sys.executable, "-c", "import time, sys; time.sleep(1); sys.exit(3)"]
    nodes = [NodeProcess("sleeper", sleeper), NodeProcess("crasher", crasher)]
    started = time.monotonic()
    assert Supervisor(nodes, dict(os.environ)).run(finisher=None) == 1
    assert "node crasher exited with code 3" in capfd.readouterr().err
    assert nodes[0].process.returncode == -signal.SIGINT  # stopped by the first signal of the shutdown
    assert time.monotonic() - started < 10


def test_sigterm_stops_the_launched_graph(tmp_path):
    launch = subprocess.Popen([str(BIN / "kneesim"), "launch", "--no-bag"], env=env_for(domain_id(3)),
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not any("[plant]: stepping" in line for line in lines):
        lines.append(launch.stdout.readline())  # nodes up, the plant stepping
    assert launch.poll() is None, "".join(lines)
    time.sleep(1.0)
    launch.send_signal(signal.SIGTERM)
    output, _ = launch.communicate(timeout=60)
    output = "".join(lines) + output
    assert launch.returncode == 0, output
    assert "SIGTERM: stopping the graph" in output
    assert "SIGKILL" not in output and "Traceback" not in output
    assert "[plant]" in output  # the plant's loop report: it stopped on the SIGINT of the shutdown
