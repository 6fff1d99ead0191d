"""The ``fsm_ic`` node: the FSM impedance controller on the sensor topics.

A thin wrapper of :class:`knee_fsm_ic.controller.FsmImpedanceController`.
Per sensor sample (a ``/knee/joint_state`` and the ``/knee/pylon_wrench`` with
the same stamp, in either order) it steps the controller and publishes the
torque command stamped with the sample's stamp (the plant's lockstep pairing)
and one ``/knee/fsm/state`` row; on each transition a ``/knee/gait_event``
with the evidence that fired it and the new ``/knee/phase``.

``/knee/impedance_command`` sets are validated against the bounds and queued
for the next heel strike; a refused one is logged with its reason and
reported on ``/knee/fault``. ``/knee/impedance`` (latched) always holds the
set in force and the index of the update that set it.

A sample with a NaN or a malformed field is not a crash: the controller
rejects it (held torque, then 0 Nm, see the controller), the node counts it,
logs it (throttled) and reports the first of each run of bad samples.
"""

from __future__ import annotations

import math
import sys
from array import array

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from gait_sim.node_support import (
    EXIT_OK,
    Param,
    StartupError,
    declare,
    diagnostic,
    multiarray,
    publisher,
    run_node,
    spin_hot,
    subscription,
)
from gait_sim.sample import SensorSample
from gait_sim.subject import load_subject
from rclpy.node import Node
from std_msgs.msg import String

from gait_sim import contract as c
from knee_fsm_ic.controller import FsmImpedanceController
from knee_fsm_ic.impedance import ImpedanceSet
from knee_fsm_ic.settings import load_controller_config

PARAMS = (
    Param("subject", "AB1", "subject name or YAML path (for the body weight the detector scales loads by)"),
    Param("controller_config", "", "controller YAML ('' = the packaged config/controller.yaml)"),
    Param("sample_period_s", 1.0 / c.DEFAULT_RATE_HZ, "plant sample period [s]; stamps map back to k * period",
          range=(0.0002, 0.01)),
)


class FsmNode(Node):
    """Runs the controller per sensor sample and publishes its command, state and events."""

    def __init__(self) -> None:
        super().__init__(c.FSM_NODE)
        p = declare(self, PARAMS)
        self.period_s = p["sample_period_s"]
        config = load_controller_config(p["controller_config"] or None)  # ConfigError: exit 2
        subject = load_subject(p["subject"])
        self.controller = FsmImpedanceController(config, body_weight_n=subject.body.mass_kg * 9.81)
        initial = declare(self, (Param(
            "initial_impedance", config.impedance.to_set().as_array().ravel().tolist(),
            "impedance at start, 12 values phase-major [K Nm/deg, theta_e deg, C Nms/deg] x STF..SWE "
            "(default: the controller config's)"),))["initial_impedance"]
        if len(initial) != 12:
            raise StartupError(f"parameter initial_impedance: 12 values needed, got {len(initial)}")
        accepted, reason = self.controller.set_impedance(ImpedanceSet.from_array(np.reshape(initial, (4, 3))))
        if not accepted:
            raise StartupError(f"parameter initial_impedance: {reason}")

        self._pub_command = publisher(self, c.TORQUE_COMMAND)
        self._pub_state = publisher(self, c.FSM_STATE)
        self._pub_phase = publisher(self, c.PHASE)
        self._pub_event = publisher(self, c.GAIT_EVENT)
        self._pub_impedance = publisher(self, c.IMPEDANCE)
        self._pub_fault = publisher(self, c.FAULT)
        subscription(self, c.JOINT_STATE, self._on_joint_state)
        subscription(self, c.PYLON_WRENCH, self._on_wrench)
        subscription(self, c.IMPEDANCE_COMMAND, self._on_impedance_command)

        self._command = c.msg_type(c.TORQUE_COMMAND.type)()
        self._command.name = [c.JOINT_NAME]
        self._state = multiarray((("field", len(c.FSM_STATE_FIELDS)),))
        self._impedance = multiarray(c.IMPEDANCE_DIMS, extra=1)
        # Halves of samples waiting for their other half, by stamp [ns]: the joint state and
        # the wrench of one stamp pair up, in either order (a bag replayed fast can deliver
        # several of one topic before the other's).
        self._joints: dict[int, tuple[float, float, float]] = {}
        self._loads: dict[int, float] = {}
        self.unpaired = 0
        self.samples = 0
        self.bad_samples = 0
        self._last_rejected = 0
        self._in_bad_run = False
        self._index_in_force = -1.0
        self._index_pending: float | None = None
        self.refused_updates = 0
        self._publish_impedance()
        self._publish_phase()

    # -- sensor samples -------------------------------------------------------------------

    def _on_joint_state(self, msg) -> None:
        stamp = msg.header.stamp
        ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        position, velocity, effort = msg.position, msg.velocity, msg.effort
        if len(position) == 1 and len(velocity) == 1:
            values = (position[0], velocity[0], effort[0] if len(effort) == 1 else math.nan)
        else:  # malformed: the controller rejects the sample like a NaN one
            values = (math.nan, math.nan, math.nan)
        load = self._loads.pop(ns, None)
        if load is None:
            self._joints[ns] = values
        else:
            self._step(stamp, ns, values, load)

    def _on_wrench(self, msg) -> None:
        stamp = msg.header.stamp
        ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        values = self._joints.pop(ns, None)
        if values is None:
            self._loads[ns] = msg.wrench.force.z
        else:
            self._step(stamp, ns, values, msg.wrench.force.z)

    def _drop_unpaired(self, ns: int) -> None:
        """Forget halves older than the sample at ``ns``: their other half was lost."""
        for halves in (self._joints, self._loads):
            stale = [k for k in halves if k < ns]
            for k in stale:
                del halves[k]
            if stale:
                self.unpaired += len(stale)
                self.get_logger().warn(f"{len(stale)} half sample(s) without a partner before "
                                       f"t={ns * 1e-9:.3f} s ({self.unpaired} so far)",
                                       throttle_duration_sec=1.0)

    def _step(self, stamp, ns: int, joint: tuple[float, float, float], load: float) -> None:
        if self._joints or self._loads:
            self._drop_unpaired(ns)
        controller = self.controller
        t = c.time_of(stamp.sec, stamp.nanosec, self.period_s)
        angle, velocity, measured = joint
        sample = SensorSample(t, angle, velocity, load, measured)
        pending = controller.pending_impedance
        torque = controller.step(sample)
        self.samples += 1

        command = self._command
        command.header.stamp = stamp
        command.effort = array("d", (torque,))
        self._pub_command.publish(command)
        phase = controller.phase
        self._state.data = array("d", (t, angle, velocity, load, torque,
                                       c.SAFE_PHASE_CODE if phase is None else float(phase)))
        self._pub_state.publish(self._state)

        if controller.rejected_samples != self._last_rejected:
            self._rejected(sample, stamp)
        else:
            self._in_bad_run = False
        if pending is not None and controller.pending_impedance is None:
            self._index_in_force, self._index_pending = self._index_pending, None
            self.get_logger().info(f"impedance update {self._index_in_force:.0f} in force at t={t:.3f} s")
            self._publish_impedance()
        events = controller.drain_events()
        for event in events:
            self._publish_event(event, stamp)
        for fault in controller.drain_faults():
            self._publish_fault(fault.kind, fault.message, stamp, DiagnosticStatus.ERROR)
        if events or self._phase_shown != phase:
            self._publish_phase()

    def _rejected(self, sample: SensorSample, stamp) -> None:
        self._last_rejected = self.controller.rejected_samples
        self.bad_samples += 1
        message = (f"rejected sample t={sample.t:.3f} s: angle {sample.knee_angle}, velocity "
                   f"{sample.knee_velocity}, load {sample.pylon_load} ({self.bad_samples} rejected so far)")
        self.get_logger().warn(message, throttle_duration_sec=1.0)
        if not self._in_bad_run:  # one fault per run of bad samples, not one per sample
            self._in_bad_run = True
            self._publish_fault("rejected_sample", message, stamp, DiagnosticStatus.WARN)

    # -- impedance updates ----------------------------------------------------------------

    def _on_impedance_command(self, msg) -> None:
        data = np.asarray(msg.data, dtype=float)
        if data.size != 13:
            self._refuse(math.nan, f"expected 13 values (4x3 impedance + update index), got {data.size}")
            return
        index = float(data[12])
        accepted, reason = self.controller.queue_impedance(ImpedanceSet.from_array(data[:12].reshape(4, 3)))
        if not accepted:
            self._refuse(index, reason)
            return
        self._index_pending = index
        self.get_logger().info(f"impedance update {index:.0f} queued for the next heel strike")

    def _refuse(self, index: float, reason: str) -> None:
        self.refused_updates += 1
        message = f"refused impedance update {index:.0f}: {reason}"
        self.get_logger().error(message)
        self._publish_fault("rejected_update", message, self._stamp_now(), DiagnosticStatus.WARN)

    def run(self, executor) -> int:
        spin_hot(self, executor)
        return EXIT_OK

    # -- publishing -----------------------------------------------------------------------

    def _stamp_now(self):
        return self.get_clock().now().to_msg()

    def _publish_impedance(self) -> None:
        values = self.controller.impedance.as_array().ravel().tolist()
        self._impedance.data = array("d", [*values, self._index_in_force])
        self._pub_impedance.publish(self._impedance)

    def _publish_phase(self) -> None:
        phase = self.controller.phase
        self._phase_shown = phase
        self._pub_phase.publish(String(data=c.SAFE_PHASE_NAME if phase is None else phase.name))

    def _publish_event(self, event, stamp) -> None:
        old = "SAFE" if event.from_phase is None else event.from_phase.name
        values = {"t": event.t, "from": old, "to": event.to_phase.name, "belief": event.belief,
                  "conflict": event.conflict, "stride": event.stride}
        for name, masses in event.sources:
            values[name] = f"{masses.transition:.4f}/{masses.no_transition:.4f}/{masses.ignorance:.4f}"
        self._pub_event.publish(diagnostic(c.GAIT_EVENT_STATUS, f"{old}->{event.to_phase.name}", values, stamp))

    def _publish_fault(self, kind: str, message: str, stamp, level: bytes) -> None:
        self._pub_fault.publish(diagnostic(f"{c.FSM_NODE}/{kind}", message, {"samples": self.samples}, stamp,
                                           level))


def main(args: list[str] | None = None) -> int:
    return run_node(c.FSM_NODE, FsmNode, args)


if __name__ == "__main__":
    sys.exit(main())
