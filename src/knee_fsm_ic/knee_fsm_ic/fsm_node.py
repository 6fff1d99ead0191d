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

Each input is taken only from its owner node: the sensor topics from
``sensor_publisher`` (the plant), impedance commands from
``impedance_publisher`` (impedance_update), by the publisher's GID (see
``node_support.SenderGuard``); another publisher is reported on
``/knee/fault`` (``fsm_ic/foreign_publisher``) and ``/diagnostics``, and its
messages are dropped, so a forged sample can neither restart the controller
nor feed it. A stamp that is no sample time (negative, nanosec >= 1e9) and an
update index that is not an integer (NaN, inf, a fraction) are rejected and
reported. Half samples waiting for their partner are kept within
``PAIR_WINDOW_S`` after the newest sample and ``MAX_HALVES`` at most; the
dropped ones are counted (``future_halves_dropped``) and reported.

A sample with a NaN or a malformed field is not a crash: the controller
rejects it (held torque, then 0 Nm, see the controller), the node counts it,
logs it (throttled) and reports the first of each run of bad samples.

Safety envelope (:mod:`knee_fsm_ic.watchdog`):

- *Sample watchdog.* No sample for ``watchdog_window_s`` (wall time in
  ``mode: realtime``, sample stamps in both modes; in lockstep a wall-clock
  silence is a paused plant) trips safe mode: damping-only torque
  ``-safe_damping_nms_per_deg * omega``. On a wall-clock trip the node sends
  that torque at once, computed on the last velocity and stamped 1 ns after
  the last sample (the real-time plant applies the newest command). The FSM
  keeps running on the samples that arrive, so phases stay in order; after
  ``watchdog_recover_samples`` regular samples the impedance torque is back.
  Trip and recovery go to ``/knee/fault`` (``fsm_ic/watchdog``, ERROR then OK).
- *Torque limit.* Every command is clipped to the controller's
  ``torque_limit_nm`` (a non-finite one is sent as 0 Nm).
- *Impedance rate limit.* An update changing a parameter by more than
  ``max_impedance_step`` from the set in force is refused with the reason,
  like an out-of-bounds one (except a return to the initial set, the safety
  reset).

A first sample stamped after ``JOIN_AFTER_S`` means fsm_ic was (re)started on
a plant already walking: the controller starts in the phase the sensors say
(``controller.phase_from_sensors``: stance or swing by the load, flexion or
extension by the knee velocity), not in STF, and the torque ramps in from
0 Nm by at most ``join_torque_step_nm`` per sample until it meets the
controller's; reported as ``fsm_ic/joined``. A fresh trial (first sample at
t = 0.001 s) starts, as the in-process loop does, in the phase its first
sample gives (the same function; SWF at the plant's start at the swing peak)
at the full impedance torque.

A sample stamped more than ``RESTART_GAP_S`` before the last one means the
plant was restarted (a new trial from t = 0): the node starts a fresh
controller on the impedance in force (a pending update stays pending) and a
fresh watchdog, drops the unpaired halves of the old run, and reports a
``plant_restart`` fault.

``/diagnostics`` carries, once a second of wall time: sample rate, samples,
rejected samples and updates, watchdog state, trips and longest gap, FSM
phase, strides and the controller's timeouts.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from kneesim_core.codecs import (
    CodecError,
    decode_impedance_command,
    encode_bounds,
    encode_impedance,
    encode_status,
)
from kneesim_core.node_support import (
    EXIT_OK,
    Decoded,
    Diagnostics,
    GraphNode,
    Guarded,
    HotTopics,
    Param,
    Rejections,
    SenderGuard,
    StartupError,
    declare,
    fsm_state_template,
    gc_param,
    index_problem,
    joint_state_template,
    publisher,
    pylon_wrench_template,
    run_node,
    stamp_problem,
    subscription,
)
from kneesim_core.phases import IMPEDANCE_SHAPE, IMPEDANCE_SIZE
from kneesim_core.sample import SensorSample
from std_msgs.msg import String

from knee_fsm_ic.controller import FsmImpedanceController, phase_from_sensors
from knee_fsm_ic.impedance import ImpedanceSet, Phase
from knee_fsm_ic.settings import load_controller_config
from knee_fsm_ic.watchdog import (
    RECOVERED,
    TRIPPED,
    SampleWatchdog,
    WatchdogEvent,
    damping_torque,
    rate_violation,
)
from kneesim_core import contract as c

SERVICE_EVERY = 100  # samples between two turns of the executor (parameter services, diagnostics)
RESTART_GAP_S = 1.0  # stamps going back by more than this: the plant was restarted [s]
SERVICE_PERIOD_S = 0.05  # and at least this often [s of wall time] (see node_support.spin_hot)
IDLE_S = 0.05  # longest wait for a sample before the executor gets a turn [s]
# Halves of samples waiting for their partner: at most this many, and none stamped more than
# PAIR_WINDOW_S after the newest complete sample (a stamp far in the future would otherwise be
# kept forever). The margin is the sensor topics' history depth, so that pairing loses no
# sample the queues keep: a bag records by receive time, and a recorder that fell behind on
# one topic on a loaded machine replays it late; on CI (stop 32) one topic lagged the other
# by over 1 s, the old window, and 243 samples were dropped.
MAX_HALVES = c.SAMPLE_DEPTH
PAIR_WINDOW_S = c.SAMPLE_DEPTH * 1e-3
# A first sample stamped later than this: fsm_ic (re)started on a plant already walking [s].
JOIN_AFTER_S = 0.1

PARAMS = (
    Param("body_weight_n", float, "the subject's body weight [N], which the detector scales loads by "
          "(required: kneesim launch passes the subject's, gait_sim.subject.body_weight_n)",
          range=(100.0, 2000.0)),
    Param("controller_config", "", "controller YAML ('' = the packaged config/controller.yaml)"),
    Param("sample_period_s", 1.0 / c.DEFAULT_RATE_HZ, "plant sample period [s]; stamps map back to k * period",
          range=(0.0002, 0.01)),
    Param("mode", "lockstep", "the plant's mode: the watchdog measures wall-clock gaps in realtime only",
          choices=("lockstep", "realtime")),
    Param("watchdog_window_s", 0.02, "longest gap between two sensor samples before safe mode [s]",
          range=(0.002, 10.0)),
    Param("watchdog_recover_samples", 20, "regular samples in a row that end the watchdog's safe mode",
          range=(1, 100000)),
    Param("safe_damping_nms_per_deg", 0.05, "damping C of the watchdog's damping-only safe mode [Nms/deg]",
          range=(0.0, 0.3), read_only=False),
    Param("diagnostics_period_s", 1.0, "period of /diagnostics [s of wall time]", range=(0.05, 60.0)),
    Param("join_torque_step_nm", 2.0, "joining a walk in progress (first sample after JOIN_AFTER_S): the "
          "torque ramps in from 0 Nm by at most this much per sample [Nm]", range=(0.01, 80.0)),
    Param("sensor_publisher", c.PLANT_NODE, "the only node whose sensor samples are taken ('' = any: "
          "tests and bag replay)"),
    Param("impedance_publisher", c.UPDATE_NODE, "the only node whose impedance commands are taken "
          "('' = any: tests and tools)"),
    gc_param(),
)


def _joint_state_values(msg) -> tuple:
    """(sec, nanosec, angle, velocity, measured torque) of a joint state; NaN where it is malformed."""
    stamp = msg.header.stamp
    position, velocity, effort = msg.position, msg.velocity, msg.effort
    if len(position) == 1 and len(velocity) == 1:
        return stamp.sec, stamp.nanosec, position[0], velocity[0], effort[0] if len(effort) == 1 else math.nan
    return stamp.sec, stamp.nanosec, math.nan, math.nan, math.nan  # rejected like a NaN sample


def _wrench_values(msg) -> tuple:
    return msg.header.stamp.sec, msg.header.stamp.nanosec, msg.wrench.force.z


# `_phase_shown` before /knee/phase has shown anything (None already means safe mode).
NOTHING_SHOWN = object()


class FsmNode(GraphNode):
    """Runs the controller per sensor sample and publishes its command, state and events."""

    def __init__(self) -> None:
        super().__init__(c.FSM_NODE)
        p = declare(self, PARAMS)
        self.period_s = p["sample_period_s"]
        config = load_controller_config(p["controller_config"] or None)  # ConfigError: exit 2
        self._config, self._body_weight = config, p["body_weight_n"]
        self.controller = FsmImpedanceController(config, body_weight_n=self._body_weight)
        # Defaults from the controller configuration, where these values live.
        config_defaults = declare(self, (
            Param("initial_impedance", config.impedance.to_set().as_array().ravel().tolist(),
                  "impedance at start, 12 values phase-major [K Nm/deg, theta_e deg, C Nms/deg] x STF..SWE "
                  "(default: the controller config's)"),
            Param("max_impedance_step", config.max_impedance_step.as_array().tolist(),
                  "largest change per update of [K Nm/deg, theta_e deg, C Nms/deg]; larger updates are "
                  "refused (default: the controller config's)"),
        ))
        initial = config_defaults["initial_impedance"]
        if len(initial) != IMPEDANCE_SIZE:
            raise StartupError(f"parameter initial_impedance: {IMPEDANCE_SIZE} values needed, "
                               f"got {len(initial)}")
        initial_set = ImpedanceSet.from_array(np.reshape(initial, IMPEDANCE_SHAPE))
        accepted, reason = self.controller.set_impedance(initial_set)
        if not accepted:
            raise StartupError(f"parameter initial_impedance: {reason}")
        self._initial = np.reshape(np.asarray(initial, dtype=float), IMPEDANCE_SHAPE)
        step = self._max_step = np.asarray(config_defaults["max_impedance_step"], dtype=float)
        if step.shape != (3,) or not (np.isfinite(step).all() and (step > 0).all()):
            raise StartupError(f"parameter max_impedance_step: 3 finite values > 0 needed, got {step}")
        self._watchdog_args = (p["watchdog_window_s"], p["watchdog_recover_samples"], p["mode"] == "realtime")
        self.watchdog = SampleWatchdog(*self._watchdog_args)
        self.plant_restarts = 0
        self._last_t = -math.inf
        self._last_stamp = None
        self._last_velocity = 0.0
        self.clipped_torques = 0
        self._join_step = p["join_torque_step_nm"]
        self._ramp_from: float | None = None  # while ramping in: the last torque sent [Nm]

        self._pub_command = publisher(self, c.TORQUE_COMMAND)
        self._pub_state = publisher(self, c.FSM_STATE)
        self._pub_phase = publisher(self, c.PHASE)
        self._pub_event = publisher(self, c.GAIT_EVENT)
        self._pub_impedance = publisher(self, c.IMPEDANCE)
        # Latched: the update node clips its increments to the bounds enforced here, not to a copy.
        self._pub_bounds = publisher(self, c.IMPEDANCE_BOUNDS)
        self._pub_bounds.publish(encode_bounds(self.controller.bounds.as_array()))
        self._pub_fault = publisher(self, c.FAULT)
        # The sensor samples are read from their serialised form where the plant's layout
        # allows (see Decoded): deserialising a message object costs more than the controller.
        # Each input is taken only from the node that owns it (see node_support.SenderGuard): a
        # forged sample could restart the controller, a forged update retune it.
        self.rejections = Rejections(self, lambda kind, message: self._publish_fault(
            kind, message, self._stamp_now(), DiagnosticStatus.WARN))
        owners = ((c.JOINT_STATE, "sensor_publisher"), (c.PYLON_WRENCH, "sensor_publisher"),
                  (c.IMPEDANCE_COMMAND, "impedance_publisher"))
        self.sender_guards = [SenderGuard(self, topic, p[param], self._foreign_publisher)
                              for topic, param in owners]
        joint_guard, wrench_guard, self._impedance_guard = self.sender_guards
        subscription(self, c.JOINT_STATE, Guarded(joint_guard, Decoded(
            joint_state_template("position", "velocity", "effort"), _joint_state_values, self._on_joint_state)))
        subscription(self, c.PYLON_WRENCH, Guarded(wrench_guard, Decoded(
            pylon_wrench_template(), _wrench_values, self._on_wrench)))
        subscription(self, c.IMPEDANCE_COMMAND, Guarded(self._impedance_guard, self._on_impedance_command))
        self._started_ns = time.time_ns()  # commands published before: the latched history

        # The per-sample messages go out from serialised templates (see CdrTemplate).
        self._command = joint_state_template("effort")
        self._state = fsm_state_template()
        # Halves of samples waiting for their other half, by stamp [ns]: the joint state and
        # the wrench of one stamp pair up, in either order (a bag replayed fast can deliver
        # several of one topic before the other's).
        self._joints: dict[int, list[float]] = {}  # angle, velocity, measured torque
        self._loads: dict[int, float] = {}
        self.unpaired = 0
        self.future_halves = 0  # dropped: stamped beyond PAIR_WINDOW_S, or beyond MAX_HALVES waiting
        self._newest_ns = -1  # stamp of the newest complete sample
        self.samples = 0
        self.bad_samples = 0
        self._last_rejected = 0
        self._in_bad_run = False
        self._index_in_force = -1.0
        self._index_pending: float | None = None
        self.refused_updates = 0
        self._publish_impedance()
        # /knee/phase waits for the first sample: a fresh controller takes its phase from it.
        self._phase_shown: Phase | None | object = NOTHING_SHOWN
        self.diagnostics = Diagnostics(self, self._health, p["diagnostics_period_s"])

    # -- sensor samples -------------------------------------------------------------------

    def _on_joint_state(self, values: tuple) -> None:
        sec, nanosec, *joint = values
        ns = self._stamp_ns(c.JOINT_STATE, sec, nanosec)
        if ns is None:
            return
        load = self._loads.pop(ns, None)
        if load is None:
            self._keep_half(self._joints, ns, joint, c.JOINT_STATE)
        else:
            self._step(Time(sec=sec, nanosec=nanosec), ns, joint, load)

    def _on_wrench(self, values: tuple) -> None:
        sec, nanosec, load = values
        ns = self._stamp_ns(c.PYLON_WRENCH, sec, nanosec)
        if ns is None:
            return
        joint = self._joints.pop(ns, None)
        if joint is None:
            self._keep_half(self._loads, ns, load, c.PYLON_WRENCH)
        else:
            self._step(Time(sec=sec, nanosec=nanosec), ns, joint, load)

    def _stamp_ns(self, topic: c.Topic, sec: int, nanosec: int) -> int | None:
        """The stamp [ns] of a sensor message, or None (rejected, reported) if it is no sample time."""
        problem = stamp_problem(sec, nanosec)
        if problem is not None:
            self.rejections("stamp", f"{topic.name}: {problem}")
            return None
        return sec * 1_000_000_000 + nanosec

    def _keep_half(self, halves: dict, ns: int, half, topic: c.Topic) -> None:
        """Keep a half sample for its partner, within the window: memory is bounded whatever the stamps."""
        if self._newest_ns >= 0 and ns > self._newest_ns + PAIR_WINDOW_S * 1e9:
            self.future_halves += 1
            self.rejections("future_stamp", f"{topic.name} stamped {ns * 1e-9:.3f} s, more than "
                            f"{PAIR_WINDOW_S:g} s after the newest sample ({self._newest_ns * 1e-9:.3f} s)")
            return
        if len(halves) >= MAX_HALVES:
            del halves[next(iter(halves))]  # the longest waiting
            self.future_halves += 1
            self.rejections("future_stamp", f"more than {MAX_HALVES} halves of {topic.name} wait for a partner")
        halves[ns] = half

    def _drop_unpaired(self, ns: int) -> None:
        """Forget halves older than the sample at ``ns``: their other half was lost.

        Each topic's halves arrive in stamp order, so the stale ones are at the front: with a
        topic seconds behind the other, thousands wait, and scanning them all per sample would
        make fsm_ic fall further behind.
        """
        for halves in (self._joints, self._loads):
            stale = 0
            while halves and (oldest := next(iter(halves))) < ns:
                del halves[oldest]
                stale += 1
            if stale:
                self.unpaired += stale
                self.get_logger().warn(f"{stale} half sample(s) without a partner before "
                                       f"t={ns * 1e-9:.3f} s ({self.unpaired} so far)",
                                       throttle_duration_sec=1.0)

    def _step(self, stamp, ns: int, joint: list[float], load: float) -> None:
        if self._joints or self._loads:
            self._drop_unpaired(ns)
        controller = self.controller
        t = c.time_of(stamp.sec, stamp.nanosec, self.period_s)
        if t < self._last_t - RESTART_GAP_S:
            self._plant_restarted(t, stamp)
        self._last_t = max(self._last_t, t)
        self._newest_ns = max(self._newest_ns, ns)
        angle, velocity, measured = joint
        sample = SensorSample(t, angle, velocity, load, measured)
        if self.samples == 0 and t > JOIN_AFTER_S:
            self._join(sample, stamp)
        pending = controller.pending_impedance
        watch = self.watchdog.on_sample(t, time.perf_counter())
        torque = controller.step(sample)
        if self.watchdog.tripped:
            torque = damping_torque(velocity, self.get_parameter("safe_damping_nms_per_deg").value,
                                    controller.torque_limit_nm)
        torque = self._limited(torque)
        if self._ramp_from is not None:
            torque = self._ramped(torque, t)
        self.samples += 1
        self._last_stamp, self._last_velocity = stamp, velocity
        if watch is not None:
            self._watchdog_event(watch, stamp, "sample")

        self._pub_command.publish(self._command.pack(stamp.sec, stamp.nanosec, torque))
        phase = controller.phase
        self._pub_state.publish(self._state.pack(t, angle, velocity, load, torque,
                                                 c.SAFE_PHASE_CODE if phase is None else float(phase)))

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
        if events or self._phase_shown is not phase:
            self._publish_phase()

    def _join(self, sample: SensorSample, stamp) -> None:
        """fsm_ic started on a walk in progress: the phase from the sensors, the torque ramped in."""
        phase = phase_from_sensors(sample, self._body_weight)
        self.controller.join(phase)
        self._ramp_from = 0.0
        message = (f"joined a walk in progress at t={sample.t:.3f} s: phase {phase.name} from the sensors "
                   f"(load {sample.pylon_load:.0f} N, knee velocity {sample.knee_velocity:.2f} rad/s); torque "
                   f"ramped in from 0 Nm by at most {self._join_step:g} Nm a sample")
        self.get_logger().warn(message)
        self._publish_fault("joined", message, stamp, DiagnosticStatus.WARN, phase=phase.name)

    def _ramped(self, torque: float, t: float) -> float:
        """The torque at most ``join_torque_step_nm`` from the last one sent, until it has caught up."""
        last = self._ramp_from
        if abs(torque - last) <= self._join_step:
            self._ramp_from = None
            self.get_logger().info(f"torque ramped in at t={t:.3f} s")
            return torque
        self._ramp_from = last + math.copysign(self._join_step, torque - last)
        return self._ramp_from

    def _plant_restarted(self, t: float, stamp) -> None:
        """A new trial: a fresh controller on the impedance in force, a fresh watchdog, no old halves."""
        old = self.controller
        self.controller = FsmImpedanceController(self._config, body_weight_n=self._body_weight)
        self.controller.set_impedance(old.impedance)
        if old.pending_impedance is not None:
            self.controller.queue_impedance(old.pending_impedance)
        self.watchdog = SampleWatchdog(*self._watchdog_args)
        self._joints = {k: v for k, v in self._joints.items() if k <= stamp.sec * 1_000_000_000 + stamp.nanosec}
        self._loads = {k: v for k, v in self._loads.items() if k <= stamp.sec * 1_000_000_000 + stamp.nanosec}
        self.plant_restarts += 1
        message = (f"sample time went back from {self._last_t:.3f} s to {t:.3f} s: plant restarted "
                   f"({self.plant_restarts}); fresh controller on the impedance in force")
        self._last_rejected, self._last_t, self._newest_ns = 0, -math.inf, -1
        self.get_logger().warn(message)
        self._publish_fault("plant_restart", message, stamp, DiagnosticStatus.WARN)
        self._phase_shown = NOTHING_SHOWN  # the fresh controller's phase, from its first sample

    def _limited(self, torque: float) -> float:
        """The command within the device limit; a non-finite torque is sent as 0 Nm."""
        limit = self.controller.torque_limit_nm
        if math.isfinite(torque) and -limit <= torque <= limit:
            return torque
        self.clipped_torques += 1
        return min(limit, max(-limit, torque)) if math.isfinite(torque) else 0.0

    def _watchdog_event(self, event: WatchdogEvent, stamp, detected_by: str) -> None:
        """Log and publish a trip or recovery; ``detected_by`` is "timer" for a trip on a silence
        (which also sent a damping command of its own, stamped 1 ns after the last sample) or
        "sample" for one seen when a late sample arrived (answered like any sample)."""
        if event.kind == TRIPPED:
            message = (f"no sensor sample for {event.gap_s * 1e3:.1f} ms ({event.clock} clock) after "
                       f"t={event.stamp_s:.3f} s, window {self.watchdog.window_s * 1e3:g} ms: "
                       "safe mode, damping-only torque")
            self.get_logger().error(message)
            self._publish_fault("watchdog", message, stamp, DiagnosticStatus.ERROR, state=TRIPPED,
                                gap_ms=event.gap_s * 1e3, clock=event.clock, detected_by=detected_by)
        elif event.kind == RECOVERED:
            message = (f"sensor samples regular again at t={event.stamp_s:.3f} s after a gap of "
                       f"{event.gap_s * 1e3:.1f} ms: impedance control resumed in {self._phase_name()}")
            self.get_logger().info(message)
            self._publish_fault("watchdog", message, stamp, DiagnosticStatus.OK, state=RECOVERED,
                                gap_ms=event.gap_s * 1e3, clock=event.clock, detected_by=detected_by)

    def poll(self) -> None:
        """Real time: trip on a wall-clock silence and command damping-only torque at once."""
        event = self.watchdog.poll(time.perf_counter())
        if event is None or self._last_stamp is None:
            return
        stamp = self._last_stamp
        after = type(stamp)(sec=stamp.sec, nanosec=stamp.nanosec + 1) if stamp.nanosec < 999_999_999 \
            else type(stamp)(sec=stamp.sec + 1, nanosec=0)
        torque = self._limited(damping_torque(self._last_velocity,
                                              self.get_parameter("safe_damping_nms_per_deg").value,
                                              self.controller.torque_limit_nm))
        self._pub_command.publish(self._command.pack(after.sec, after.nanosec, torque))
        self._watchdog_event(event, after, "timer")

    def _phase_name(self) -> str:
        phase = self.controller.phase
        return c.SAFE_PHASE_NAME if phase is None else phase.name

    def _foreign_publisher(self, message: str) -> None:
        self.get_logger().error(message)
        self._publish_fault("foreign_publisher", message, self._stamp_now(), DiagnosticStatus.WARN)

    def _health(self) -> tuple[bytes, str, dict]:
        wd = self.watchdog
        for guard in self.sender_guards:
            guard.check_graph()
        foreign = sum(guard.foreign_publishers for guard in self.sender_guards)
        if wd.tripped:
            level, message = DiagnosticStatus.ERROR, "watchdog: no sensor samples, damping-only safe mode"
        elif foreign:
            level, message = DiagnosticStatus.WARN, f"{foreign} foreign publisher(s) on its inputs"
        elif self.controller.safe_mode:
            level, message = DiagnosticStatus.WARN, "controller safe mode (no transition within its timeout)"
        else:
            level, message = DiagnosticStatus.OK, f"running, phase {self._phase_name()}"
        return level, message, {
            "sample_rate_hz": self.diagnostics.rate("samples", self.samples),
            "samples": self.samples, "rejected_samples": self.bad_samples, "unpaired_halves": self.unpaired,
            "watchdog": "tripped" if wd.tripped else "ok", "watchdog_trips": wd.trips,
            "watchdog_recoveries": wd.recoveries, "longest_gap_ms": wd.longest_gap_s * 1e3,
            "phase": self._phase_name(), "strides": self.controller.strides,
            "controller_timeouts": self.controller.timeouts, "sensor_faults": self.controller.sensor_faults,
            "refused_updates": self.refused_updates, "clipped_torques": self.clipped_torques,
            "update_in_force": int(self._index_in_force), "plant_restarts": self.plant_restarts,
            "foreign_publishers": foreign,
            "foreign_messages_refused": sum(guard.refused for guard in self.sender_guards),
            "future_halves_dropped": self.future_halves,
            **{f"rejected_{kind}": n for kind, n in self.rejections.counts.items()},
        }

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
        try:
            new, index = decode_impedance_command(msg)
        except CodecError as problem:
            self._refuse(math.nan, str(problem))
            return
        candidate = ImpedanceSet.from_array(new)
        # The index first (it is reported and kept as the update in force), then the bounds
        # (their reason is the more fundamental), then the rate limit, then queue.
        reason = index_problem(index) or candidate.violation(self.controller.bounds)
        if reason is None:
            reason = rate_violation(self.controller.impedance.as_array(), new, self._max_step, self._initial)
        accepted = reason is None
        history = self._impedance_guard.source_ns < self._started_ns
        if accepted and history:
            # Published before this fsm_ic started: the latched commands a previous instance
            # took, oldest first. Each is put in force at once, so the last is the set in force.
            accepted, reason = self.controller.set_impedance(candidate)
            if accepted:
                self._index_in_force = index
                self.get_logger().info(f"impedance update {index:.0f}, sent before this start, in force")
                self._publish_impedance()
                return
        elif accepted:
            accepted, reason = self.controller.queue_impedance(candidate)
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
        """Take samples through one reused wait set (see ``HotTopics``); poll the watchdog in between."""
        hot = HotTopics(self, list(self.subscriptions))
        taken = 0
        turn = time.perf_counter()
        while rclpy.ok():
            timeout = min(IDLE_S, self.watchdog.time_left(time.perf_counter()))
            if hot.spin_once(timeout):
                taken += 1
                if taken % SERVICE_EVERY and time.perf_counter() - turn < SERVICE_PERIOD_S:
                    continue
            else:
                self.poll()
            executor.spin_once(timeout_sec=0.0)
            turn = time.perf_counter()
        return EXIT_OK

    # -- publishing -----------------------------------------------------------------------

    def _stamp_now(self):
        return self.get_clock().now().to_msg()

    def _publish_impedance(self) -> None:
        in_force = self.controller.impedance.as_array()
        self._pub_impedance.publish(encode_impedance(in_force, self._index_in_force))

    def _publish_phase(self) -> None:
        self._phase_shown = self.controller.phase
        self._pub_phase.publish(String(data=self._phase_name()))

    def _publish_event(self, event, stamp) -> None:
        old = "SAFE" if event.from_phase is None else event.from_phase.name
        values = {"t": event.t, "from": old, "to": event.to_phase.name, "belief": event.belief,
                  "conflict": event.conflict, "stride": event.stride}
        for name, masses in event.sources:
            values[name] = f"{masses.transition:.4f}/{masses.no_transition:.4f}/{masses.ignorance:.4f}"
        self._pub_event.publish(encode_status(c.GAIT_EVENT_STATUS, f"{old}->{event.to_phase.name}", values,
                                              stamp))

    def _publish_fault(self, kind: str, message: str, stamp, level: bytes, **values) -> None:
        self._pub_fault.publish(encode_status(f"{c.FSM_NODE}/{kind}", message,
                                              {"samples": self.samples, **values}, stamp, level))


def main(args: list[str] | None = None) -> int:
    return run_node(c.FSM_NODE, FsmNode, args)


if __name__ == "__main__":
    sys.exit(main())
