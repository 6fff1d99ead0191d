"""The start-up race behind a failed lockstep equality (the update node missed the first stride, so
every update window was one stride late). The plant's side: it takes no step before the waited
nodes are subscribed to the streams they read. The update node's side: strides that close before
fsm_ic's latched impedance and bounds arrive are held for the loop, a node that joins the stream
late says so, and a gap in the stream voids the stride it falls in. Real node processes, with the
test's peer in place of the nodes they talk to."""

from __future__ import annotations

import math
import signal
import subprocess
import time

import numpy as np
from graph_peer import Peer
from knee_fsm_ic.features import StrideFeatureTracker
from knee_fsm_ic.impedance import Phase
from knee_fsm_ic.reference import synthetic_gait
from knee_fsm_ic.settings import load_controller_config
from kneesim_core.codecs import encode_bounds, encode_fsm_state, encode_impedance
from test_graph_bad_input import BIN, domain_id, env_for, start, stop

from kneesim_core import contract as c

JOINED_AT_S = 1.0  # the peer's first sample: the node "joined late"
GAP_S = 0.05  # samples left out in the middle of the third closed stride


def test_strides_before_the_latched_impedance_reach_the_loop_and_gaps_are_measured(tmp_path) -> None:
    gait = synthetic_gait(9, seed=5)
    index = np.searchsorted(gait.heel_strikes, gait.t, side="right") - 1
    x = (gait.t - gait.heel_strikes[index]) / np.diff(gait.heel_strikes)[index]
    phases = np.searchsorted([0.25, 0.62, 0.8], x, side="right")
    rows = [(t, math.radians(a), 0.0, 500.0, 0.0, float(p))
            for t, a, p in zip(gait.t + JOINED_AT_S, np.degrees(gait.true_knee_angle), phases, strict=True)]
    gap_start = gait.heel_strikes[3] + 0.5 + JOINED_AT_S
    sent = [r for r in rows if not gap_start <= r[0] < gap_start + GAP_S]
    # What a complete stream would give: the strides closed, and the one the gap voids.
    tracker = StrideFeatureTracker()
    closed = [f for r in rows if (f := tracker.update(r[0], math.degrees(r[1]), Phase(int(r[5]))))]
    assert len(closed) >= 7

    env = env_for(domain_id(47))
    peer = Peer(domain_id(47))
    log_path = tmp_path / "impedance_update.log"
    with open(log_path, "w") as log:
        update = subprocess.Popen([str(BIN / "kneesim-impedance-update")], env=env, stdout=log,
                                  stderr=subprocess.STDOUT, text=True)
    try:
        state_pub = peer.publisher(c.FSM_STATE)
        assert peer.spin_until(lambda: state_pub.get_subscription_count() > 0, timeout=90), "no subscriber"
        for k, row in enumerate(sent):
            state_pub.publish(encode_fsm_state(row))
            if k % 200 == 199:
                time.sleep(0.02)  # keep well inside the node's reliable history
        # Only now fsm_ic's latched topics: every stride so far closed before the loop could start.
        impedance_pub, bounds_pub = peer.publisher(c.IMPEDANCE), peer.publisher(c.IMPEDANCE_BOUNDS)
        config = load_controller_config()
        impedance_pub.publish(encode_impedance(config.impedance.to_set().as_array(), -1))
        bounds_pub.publish(encode_bounds(config.impedance_bounds.to_bounds().as_array()))
        # 1 settle + 4 window strides make update 0's request; with no policy server and no policy it waits.
        peer.spin_until(lambda: "update 0:" in log_path.read_text() or update.poll() is not None, timeout=60)
    finally:
        update.send_signal(signal.SIGINT)
        update.wait(timeout=30)
        peer.close()
    log = log_path.read_text()
    assert "Traceback" not in log, log[-3000:]
    held = len(closed) - 1  # the stride with the gap is void
    assert f"; {held} strides closed before it" in log, log[-3000:]
    assert "update 0: the policy server is not in the graph" in log, log[-3000:]
    assert f"joined {c.FSM_STATE.name} at t = {JOINED_AT_S:.3f} s" in log, log[-3000:]
    missed = len(rows) - len(sent)
    assert f"{missed} samples missed between" in log, log[-3000:]
    assert "the stride in progress is discarded" in log, log[-3000:]
    assert f"{missed} samples missed, 1 strides discarded, 0 restarts" in log, log[-3000:]


def test_the_plant_takes_no_step_before_the_update_node_reads_the_fsm_state(tmp_path) -> None:
    """A node named impedance_update that has matched the plant's topics but has no subscription of
    /knee/fsm/state yet: the plant waits (before the fix it started within settle_s); once the
    subscription is there, it steps."""
    domain = domain_id(48)
    plant = start([str(BIN / "kneesim-plant"), "--ros-args", "-p", "mode:=realtime", "-p", "duration_s:=0.5",
                   "-p", "stop_on_fall:=false", "-p", f"wait_for_nodes:={c.UPDATE_NODE}",
                   "-p", f"command_publisher:={c.UPDATE_NODE}", "-p", "settle_s:=0.2"], env_for(domain))
    peer = Peer(domain, name=c.UPDATE_NODE)
    try:
        joints = peer.listen(c.JOINT_STATE)
        command = peer.publisher(c.TORQUE_COMMAND)
        assert peer.spin_until(lambda: peer.matched(c.JOINT_STATE) and command.get_subscription_count() > 0,
                               timeout=90), "the plant did not come up"
        peer.spin_until(lambda: False, timeout=2.0)  # ten times settle_s
        assert joints == [], "the plant stepped before impedance_update read /knee/fsm/state"
        peer.listen(c.FSM_STATE)
        assert peer.spin_until(lambda: len(joints) > 0, timeout=30), "the plant did not start"
        assert joints[0].header.stamp.sec == 0 and joints[0].header.stamp.nanosec == 1_000_000
    finally:
        rc, output = stop(plant) if plant.poll() is None else (plant.wait(), plant.stdout.read())
        peer.close()
    assert rc == 0, output[-2000:]
