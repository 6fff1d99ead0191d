"""The plant node: steps :class:`gait_sim.plant.Plant` and publishes its sensors and clock.

Per sample ``k`` it publishes ``/knee/joint_state`` and ``/knee/pylon_wrench``
(both stamped with the sample time), ``/clock`` every ``clock_decimation``
samples and, for evaluation only, ground-truth heel strikes and toe-offs. It
applies the torque of ``/knee/torque_command``.

Two modes:

- ``lockstep``: after publishing sample ``k`` the node waits for the command
  stamped with sample ``k``'s stamp and steps with it (deterministic, as fast
  as the graph allows). A command that does not come within
  ``command_timeout_s`` (wall clock) is reported on ``/knee/fault`` and the
  step takes the *safe torque* ``-safe_damping_nms_per_deg * omega`` (damping
  only, as the device's safe mode) instead of the last command; once commands
  have been missing for ``controller_lost_s`` the controller is reported lost
  (ERROR), so a dead controller never deadlocks the plant nor leaves it
  holding a torque.
- ``realtime``: publishes on a wall-clock schedule at ``rate_hz``. The step
  to the next sample is taken as soon as the command answering the last one
  arrives (the motor holds it over the period); a command that has not
  arrived by the next tick is a missed deadline, and that step holds the
  latest command; after ``command_timeout_s`` without one, the safe torque.

Only the controller moves the knee: a torque command is applied only if it
comes from a publisher of the node ``command_publisher`` (``fsm_ic``; the
publisher's GID, checked against the ROS graph, see
``node_support.SenderGuard``) and has the contract's layout (one joint named
``knee_prosthetic``, one effort, a valid stamp, a finite value). Anything else
is rejected, counted and reported on ``/knee/fault`` (``plant/rejected_torque_command``,
at most once a second); another publisher on ``/knee/torque_command`` is
reported there (``plant/foreign_publisher``) and on ``/diagnostics``.

Before the first step it waits until the nodes named in ``wait_for_nodes``
are in the graph with their subscriptions of the streams they read
(``contract.STREAM_READERS``), and their subscriptions of its sensor topics
are matched, so that nobody misses the first samples. With
``stats_path`` set it writes loop statistics (rate, real-time factor,
sensor-to-command latency, missed deadlines) as JSON on exit.
A fall of the subject is reported on ``/knee/fault`` and, with ``stop_on_fall``,
ends the run with exit code 3 (what the in-process trial does too).

Fault injection (:mod:`gait_sim.faults`): the faults of ``faults_file`` and
those requested at run time through the ``fault_*`` parameters (set
``fault_kind`` last, or all at once: setting it injects a fault starting
``fault_delay_s`` after the current sample) act between the plant and its
sensors and motor. Each fault's start and end are reported on
``/knee/fault`` (``plant/fault_injected``, ``plant/fault_cleared``). A step
whose sample does not reach the bus complete (a load-cell dropout, a
latency filling its delay line) has no command to wait for: the plant holds
the last command, as a motor driver does.

``/diagnostics`` carries, once a second of wall time: loop rate, real-time
factor, sensor-to-command latency (p50, max over the period), missed
deadlines, command timeouts, late and rejected commands, active faults.
"""

from __future__ import annotations

import json
import math
import sys
import time
from array import array
from collections import deque
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from kneesim_core.codecs import encode_status
from kneesim_core.config import ConfigError
from kneesim_core.node_support import (
    EXIT_ERROR,
    EXIT_OK,
    Decoded,
    Diagnostics,
    GraphNode,
    Guarded,
    HotTopics,
    Param,
    Rejections,
    SenderGuard,
    declare,
    gc_param,
    joint_state_template,
    publisher,
    pylon_wrench_template,
    run_node,
    stamp_problem,
    subscription,
)
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import Executor
from rclpy.node import Node

from gait_sim.faults import FAULT_KINDS, FaultInjector, fault_from_mapping, load_faults
from gait_sim.plant import PERSONS, Plant
from gait_sim.subject import load_subject, load_task
from kneesim_core import contract as c

SERVICE_EVERY = 100  # samples between two turns of the executor (parameter services, diagnostics) ...
SERVICE_PERIOD_S = 0.05  # ... and at least this often [s of wall time] (see node_support.spin_hot)
PARAMS = (
    Param("subject", "AB1", "subject name (AB1, AB2, TF1, TF2) or subject YAML path"),
    Param("task", "treadmill", "walking task", choices=("treadmill", "level_ground")),
    Param("seed", 0, "seed of stride variability and sensor noise", range=(0, 2**31 - 1)),
    Param("person", "scripted", "who walks: scripted (reference-stride playback), reactive "
          "(gait_sim.person, walks by physics; issue 19, not yet a stable gait) or reflex "
          "(gait_sim.reflex, Geyer-Herr muscle reflexes; issue 19, not yet a stable gait)", choices=PERSONS),
    Param("mode", "lockstep", "lockstep (wait for each command) or realtime (wall-clock paced)",
          choices=("lockstep", "realtime")),
    Param("rate_hz", c.DEFAULT_RATE_HZ, "sample rate [Hz]; the physics step is 1 / rate_hz",
          range=(100.0, 5000.0)),
    Param("duration_s", 0.0, "simulated time to run [s], 0 = until shut down", range=(0.0, 1e6)),
    Param("clock_decimation", 10, "publish /clock every this many samples", range=(1, 1000)),
    Param("command_timeout_s", 0.5, "lockstep: wall-clock wait for a sample's command; realtime: silence "
          "[s] after which the safe torque (damping only) replaces the last command",
          range=(0.001, 60.0), read_only=False),
    Param("controller_lost_s", 2.0, "commands missing this long -> the controller is reported lost (ERROR) [s]",
          range=(0.01, 600.0), read_only=False),
    Param("safe_damping_nms_per_deg", 0.05, "C of the safe torque -C * omega without commands [Nms/deg]",
          range=(0.0, 0.3), read_only=False),
    Param("wait_for_nodes", "fsm_ic", "comma-separated node names to wait for before the first step"),
    Param("command_publisher", c.FSM_NODE, "the only node whose torque commands are applied ('' = any: "
          "tests and tools only)"),
    Param("startup_timeout_s", 30.0, "give up (exit 1) if those nodes are not up by then [s]",
          range=(0.1, 600.0)),
    Param("settle_s", 0.5, "wait after discovery so that every endpoint is matched [s]", range=(0.0, 30.0)),
    Param("stats_path", "", "write loop statistics as JSON here on exit ('' = do not)"),
    Param("stop_on_fall", True, "end the run (exit code 3) when the subject falls"),
    Param("faults_file", "", "fault-injection YAML (gait_sim.faults; '' = none)"),
    Param("fault_kind", "none", "run time: setting it injects this fault (with the fault_* values)",
          choices=("none", *FAULT_KINDS), read_only=False),
    Param("fault_magnitude", 0.0, "run time: the fault's magnitude (unit per kind, see gait_sim.faults)",
          range=(-5000.0, 5000.0), read_only=False),
    Param("fault_duration_s", 0.1, "run time: how long the fault lasts [s of sim time]",
          range=(0.001, 1e6), read_only=False),
    Param("fault_delay_s", 0.0, "run time: start the fault this long after the current sample [s]",
          range=(0.0, 1e6), read_only=False),
    Param("fault_probability", 0.05, "run time: encoder_spikes probability per sample", range=(0.0, 1.0),
          read_only=False),
    Param("diagnostics_period_s", 1.0, "period of /diagnostics [s of wall time]", range=(0.05, 60.0)),
    gc_param(),
)
FAULT_PARAMS = ("fault_kind", "fault_magnitude", "fault_duration_s", "fault_delay_s", "fault_probability")
EXIT_FELL = 3
# Realtime: the missed deadlines kept for the statistics file, each as (tick, published, deadline),
# and the overruns, whose ticks are skipped (lost samples), as (missed tick, resumed) [s,
# time.perf_counter, the monotonic clock every process shares], for benchmarks/loop_profile.py
# to set beside the collections and executor turns of the same moments.
MISSED_KEPT = 20000
SAFE_TORQUE_LIMIT_NM = 80.0  # the device's torque limit (fsm_ic's torque_limit_nm default)


class LatencyHistogram:
    """Sensor-to-command latencies [s] counted in fixed bins: constant memory for any run.

    Keeping every latency cost 8 bytes a sample, 29 MiB an hour at 1 kHz (the soak run's
    growth of the plant). Percentiles from 10 us bins are exact to the bin width; a latency
    beyond the last bin (0.2 s) counts in it, and the maximum is kept exactly.

    Parameters
    ----------
    bin_s : float
        Bin width [s].
    bins : int
        Number of bins.
    """

    def __init__(self, bin_s: float = 1e-5, bins: int = 20000) -> None:
        self._bin_s = bin_s
        self._counts = [0] * bins
        self._last = bins - 1
        self.count = 0
        self.max_s = math.nan

    def add(self, latency_s: float) -> None:
        self._counts[min(max(int(latency_s / self._bin_s), 0), self._last)] += 1
        self.count += 1
        if not latency_s <= self.max_s:  # also the first (max_s is nan)
            self.max_s = latency_s

    def percentile_s(self, q: float) -> float:
        """The ``q``-th percentile [s] (upper edge of its bin); nan before any latency."""
        if self.count == 0:
            return math.nan
        cumulative = np.cumsum(self._counts)
        index = int(np.searchsorted(cumulative, q / 100.0 * self.count))
        return min((index + 1) * self._bin_s, self.max_s)


def _command_values(msg) -> tuple:
    """(sec, nanosec, torque) of a torque command of the contract's layout; else (sec, nanosec, nan, why).

    The contract's command (fsm_ic's, read by the template without this) names the
    one joint and carries one effort, no position or velocity.
    """
    stamp, effort = msg.header.stamp, msg.effort
    if list(msg.name) != [c.JOINT_NAME]:
        return stamp.sec, stamp.nanosec, math.nan, f"joint names {list(msg.name)[:3]}, not [{c.JOINT_NAME}]"
    if len(effort) != 1 or len(msg.position) or len(msg.velocity):
        return stamp.sec, stamp.nanosec, math.nan, (f"{len(effort)} efforts, {len(msg.position)} positions, "
                                                    f"{len(msg.velocity)} velocities; 1, 0, 0 expected")
    return stamp.sec, stamp.nanosec, effort[0]


class PlantNode(GraphNode):
    """Publishes the plant's sensors per sample and applies the torque commands."""

    def __init__(self) -> None:
        super().__init__(c.PLANT_NODE)
        p = declare(self, PARAMS)
        self.params = p
        subject, task = load_subject(p["subject"]), load_task(p["task"])  # ConfigError: exit 2
        self.plant = Plant(subject, task, seed=p["seed"], dt=1.0 / p["rate_hz"], person=p["person"])
        self.period_s = self.plant.dt
        self._half_period_ns = round(self.period_s * 5e8)
        self._clock_decimation = p["clock_decimation"]

        self._pub_joint = publisher(self, c.JOINT_STATE)
        self._pub_wrench = publisher(self, c.PYLON_WRENCH)
        self._pub_clock = publisher(self, c.CLOCK)
        self._pub_truth = publisher(self, c.TRUTH_EVENT)
        self._pub_fault = publisher(self, c.FAULT)
        self.rejections = Rejections(self, lambda kind, message: self._fault(kind, message, log=False))
        # Commands are read from their serialised form where fsm_ic's layout allows (see Decoded),
        # and only from fsm_ic's publisher: nobody else may move the knee.
        self.command_guard = SenderGuard(self, c.TORQUE_COMMAND, p["command_publisher"],
                                         lambda message: self._fault("foreign_publisher", message))
        on_command = Decoded(joint_state_template("effort"), _command_values, self._on_command)
        self._command_sub = subscription(self, c.TORQUE_COMMAND, Guarded(self.command_guard, on_command))
        self._hot = HotTopics(self, [self._command_sub])
        self._polls: list = []  # of the nodes this loop drives (drive)

        # Per sample only the stamp and the values change: the sensor messages are
        # published from their serialised templates.
        self._stamp = Time()
        self._joint = joint_state_template("position", "velocity", "effort")
        self._wrench = pylon_wrench_template()
        self._clock_msg = c.msg_type(c.CLOCK.type)()

        self._command = 0.0
        self._velocity = 0.0  # [rad/s] of the last step, for the safe torque
        self._command_ns = -1  # stamp [ns] of the sample the last command answered
        self._ahead = None  # realtime: sample k+1, stepped before its tick with the answer to k
        self._sample_ns = -1
        self._published_at = 0.0
        self._latency = LatencyHistogram()  # the whole run's, for statistics()
        # Realtime: from a sample's tick to its publication (publishing, plus the step when the
        # answer to the previous sample came too late to step ahead). The controller's answer
        # must come within the rest of the period.
        self._publish_offset = LatencyHistogram()
        self._period_latencies = array("d")  # [s] since the last /diagnostics, then cleared
        self.rejected_commands = 0
        self.late_commands = 0
        self.command_timeouts = 0
        self.missed_deadlines = 0
        self._missed_windows: deque = deque(maxlen=MISSED_KEPT)
        self._overruns: deque = deque(maxlen=MISSED_KEPT)
        self._missing_since: float | None = None
        self._controller_lost = False
        self._lockstep = p["mode"] == "lockstep"
        self._last_command_at = time.perf_counter()
        self._fell = False
        self._strides = 0
        faults = load_faults(p["faults_file"]) if p["faults_file"] else ()  # ConfigError: exit 2
        self.faults = FaultInjector(faults, dt=self.period_s, seed=p["seed"])
        self._active_faults: set[int] = set()
        self._awaiting = False  # a complete sample went out this step: lockstep waits for its command
        self.refused_faults = 0
        self.add_on_set_parameters_callback(self._check_fault_request)
        self.add_post_set_parameters_callback(self._inject_requested)
        self.diagnostics = Diagnostics(self, self._health, p["diagnostics_period_s"], stamp=self._sim_stamp)

    def _sim_stamp(self) -> Time:
        """The plant's sim time as a header stamp: the time /clock carries."""
        sec, nanosec = c.stamp_of(self.plant.t)
        return Time(sec=sec, nanosec=nanosec)

    # -- commands -------------------------------------------------------------------------

    def _on_command(self, values: tuple) -> None:
        sec, nanosec, value, *layout = values
        ns = sec * 1_000_000_000 + nanosec
        problem = layout[0] if layout else stamp_problem(sec, nanosec)
        if problem is None and not math.isfinite(value):
            problem = f"effort {value}"
        if problem is None and ns > self._sample_ns + self._half_period_ns:
            # Answers no sample yet published: in real time it would shadow every true command after it.
            problem = f"stamped {ns * 1e-9:.3f} s, after the last sample"
        if problem is not None:
            # Not an answer: lockstep goes on waiting for a valid one (then its timeout's safe torque).
            self.rejected_commands += 1
            self.rejections("torque_command", f"t={ns * 1e-9:.3f} s: {problem}")
            return
        self._last_command_at = time.perf_counter()
        if ns != self._sample_ns:
            self.late_commands += 1  # answers an earlier sample
            # Lockstep: that sample timed out already, its command is void. Realtime: the
            # latest command is what the motor gets.
            if self._lockstep or ns <= self._command_ns:
                return
        self._command = value
        self._command_ns = ns
        if ns == self._sample_ns:
            latency = self._last_command_at - self._published_at
            self._latency.add(latency)
            self._period_latencies.append(latency)

    # -- publishing -----------------------------------------------------------------------

    def _publish(self, true_sample) -> None:
        """Publish what the (possibly faulty) sensors deliver for the physics sample ``true_sample``."""
        self._awaiting = False
        self._velocity = true_sample.knee_velocity
        delivered, load_lost = self.faults.sense(true_sample)
        for sample in delivered:
            self._publish_sensors(sample, load_lost)
        self._report_faults(true_sample.t)
        stamp = self._stamp
        stamp.sec, stamp.nanosec = c.stamp_of(true_sample.t)
        if (self.plant.steps - 1) % self._clock_decimation == 0:
            self._clock_msg.clock = stamp
            self._pub_clock.publish(self._clock_msg)
        truth = self.plant.truth
        if truth.heel_strike or truth.toe_off:
            self._strides += truth.heel_strike
            event = "heel_strike" if truth.heel_strike else "toe_off"
            self._pub_truth.publish(encode_status(c.TRUTH_EVENT_STATUS, event,
                                                  {"t": true_sample.t, "stride": self._strides}, stamp))
        if truth.fallen and not self._fell:
            self._fell = True
            self._fault("fall", f"the subject fell at t={true_sample.t:.3f} s", DiagnosticStatus.ERROR)

    def _publish_sensors(self, sample, load_lost: bool) -> None:
        sec, nanosec = c.stamp_of(sample.t)
        joint = self._joint.pack(sec, nanosec, sample.knee_angle, sample.knee_velocity, sample.knee_torque)
        self._published_at = time.perf_counter()
        self._pub_joint.publish(joint)
        if load_lost:
            return
        self._pub_wrench.publish(self._wrench.pack(sec, nanosec, sample.pylon_load))
        self._sample_ns = sec * 1_000_000_000 + nanosec
        self._awaiting = True

    def _report_faults(self, t: float) -> None:
        """Report each injected fault's start and end on /knee/fault."""
        active = {i for i, f in enumerate(self.faults.faults) if f.active(t)}
        for i in sorted(active ^ self._active_faults):
            f = self.faults.faults[i]
            started = i in active
            message = (f"{f.kind} (magnitude {f.magnitude:g}) {'injected' if started else 'cleared'} at "
                       f"t={t:.3f} s, {f.duration_s:g} s from t={f.start_s:.3f} s")
            if started:
                self.get_logger().warn(message)
            else:
                self.get_logger().info(message)
            name = f"{c.PLANT_NODE}/fault_{'injected' if started else 'cleared'}"
            values = {"t": t, "kind": f.kind, "start_s": f.start_s, "duration_s": f.duration_s,
                      "magnitude": f.magnitude}
            self._pub_fault.publish(encode_status(name, message, values, self._stamp, DiagnosticStatus.WARN))
        self._active_faults = active

    # -- run-time fault requests ----------------------------------------------------------

    def _requested_fault(self, values: dict):
        spec = {"kind": values["fault_kind"], "start_s": self.plant.t + values["fault_delay_s"],
                "duration_s": values["fault_duration_s"], "probability": values["fault_probability"]}
        if values["fault_kind"] not in ("load_dropout", "encoder_frozen"):
            spec["magnitude"] = values["fault_magnitude"]
        return fault_from_mapping(spec, "fault request")

    def _check_fault_request(self, parameters) -> SetParametersResult:
        """Refuse (with the reason) a fault request that would not validate."""
        values = {name: self.get_parameter(name).value for name in FAULT_PARAMS}
        values.update({p.name: p.value for p in parameters if p.name in FAULT_PARAMS})
        if values["fault_kind"] == "none" or not any(p.name == "fault_kind" for p in parameters):
            return SetParametersResult(successful=True)
        try:
            self._requested_fault(values)
        except ConfigError as error:
            self.refused_faults += 1
            self.get_logger().error(f"refused fault request: {error}")
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _inject_requested(self, parameters) -> None:
        if not any(p.name == "fault_kind" for p in parameters):
            return
        values = {name: self.get_parameter(name).value for name in FAULT_PARAMS}
        if values["fault_kind"] != "none":
            fault = self._requested_fault(values)
            self.faults.add(fault)
            self.get_logger().info(f"fault requested: {fault.kind} from t={fault.start_s:.3f} s "
                                   f"for {fault.duration_s:g} s, magnitude {fault.magnitude:g}")

    def _health(self) -> tuple[bytes, str, dict]:
        latency = np.asarray(self._period_latencies) * 1e3
        del self._period_latencies[:]
        active = self.faults.active(self.plant.t)
        self.command_guard.check_graph()
        if self._controller_lost or self._fell:
            level, message = DiagnosticStatus.ERROR, "controller lost" if self._controller_lost else "fallen"
        elif self.command_guard.foreign_publishers:
            level = DiagnosticStatus.WARN
            message = f"{self.command_guard.foreign_publishers} foreign publisher(s) on {c.TORQUE_COMMAND.name}"
        elif active or self._missing_since is not None:
            level, message = DiagnosticStatus.WARN, "faults injected: " + ", ".join(active) if active \
                else "torque commands missing"
        else:
            level, message = DiagnosticStatus.OK, f"stepping, {self.params['mode']}"
        return level, message, {
            "loop_rate_hz": self.diagnostics.rate("steps", self.plant.steps),
            "rtf": self.diagnostics.rate("sim", self.plant.t), "sim_s": self.plant.t,
            "latency_p50_ms": float(np.percentile(latency, 50)) if latency.size else math.nan,
            "latency_max_ms": float(latency.max()) if latency.size else math.nan,
            "missed_deadlines": self.missed_deadlines, "command_timeouts": self.command_timeouts,
            "late_commands": self.late_commands, "rejected_commands": self.rejected_commands,
            "foreign_publishers": self.command_guard.foreign_publishers,
            "foreign_commands_refused": self.command_guard.refused,
            "faults_active": ",".join(active) or "none", "refused_fault_requests": self.refused_faults,
        }

    def _fault(self, kind: str, message: str, level: bytes = DiagnosticStatus.WARN, log: bool = True) -> None:
        if log:
            self.get_logger().warn(message)
        self._pub_fault.publish(encode_status(f"{c.PLANT_NODE}/{kind}", message, {"t": self.plant.t},
                                              self._stamp, level))

    # -- main loop ------------------------------------------------------------------------

    def run(self, executor: Executor) -> int:
        if not self._wait_for_graph(executor):
            return EXIT_ERROR if rclpy.ok() else EXIT_OK  # timed out, or shut down while waiting
        mode = self.params["mode"]
        self.get_logger().info(f"stepping {self.plant.subject.name} on {self.plant.task.kind}, "
                               f"{self.plant.person} person, {mode}, {1.0 / self.period_s:g} Hz")
        steps = round(self.params["duration_s"] / self.period_s) or None
        self._started = self._last_command_at = self._turn = time.perf_counter()
        torque = 0.0
        try:
            if mode == "lockstep":
                while rclpy.ok() and (steps is None or self.plant.steps < steps) and not self._stop_now():
                    self._publish(self.plant.step(self.faults.actuate(torque, self.plant.t)))
                    torque = self._await_command() if self._awaiting else self._command
                    self._service(executor)
            else:
                self._run_realtime(executor, steps)
        finally:
            self._report()
        return EXIT_FELL if self._stop_now() else EXIT_OK

    def drive(self, companions: Sequence[Node]) -> None:
        """Run ``companions`` (fsm_ic in this process, ``kneesim launch --compose``) in this loop.

        Their subscriptions join the loop's wait set, so the wait for a sample's command
        is where fsm_ic takes the sample and answers it; their ``poll`` (fsm_ic's
        wall-clock watchdog) runs every step.
        """
        self._hot = HotTopics(self, [self._command_sub, *(sub for n in companions for sub in n.subscriptions)])
        self._polls = [n.poll for n in companions if hasattr(n, "poll")]

    def _service(self, executor: Executor) -> None:
        """A turn of the executor (parameter requests, diagnostics) every SERVICE_EVERY steps or period."""
        for poll in self._polls:
            poll()
        now = time.perf_counter()
        if self.plant.steps % SERVICE_EVERY == 0 or now - self._turn >= SERVICE_PERIOD_S:
            executor.spin_once(timeout_sec=0.0)
            self._turn = now

    def _stop_now(self) -> bool:
        return self._fell and self.params["stop_on_fall"]

    def _await_command(self) -> float:
        """Wait until the command for the sample just published arrives, or time out."""
        ns = self._sample_ns
        timeout = self.get_parameter("command_timeout_s").value
        deadline = time.perf_counter() + timeout
        while self._command_ns != ns:
            remaining = deadline - time.perf_counter()
            if remaining <= 0.0:
                # What came while this process itself stood still (a collection, preemption) is
                # taken before the command is called missing.
                while self._command_ns != ns and self._hot.spin_once(0.0):
                    pass
                if self._command_ns != ns:
                    return self._command_missing(timeout)
                break
            self._hot.spin_once(min(remaining, 0.1))
        if self._missing_since is not None:
            self.get_logger().info(f"torque commands are back at t={self.plant.t:.3f} s")
            self._missing_since, self._controller_lost = None, False
        return self._command

    def _command_missing(self, timeout: float, since: float | None = None) -> float:
        """No command within ``timeout`` [s]: the safe torque, and a fault when commands start missing.

        Lockstep calls it with the wait that timed out; realtime with ``timeout`` 0 and
        the time of the last command (``since``) once commands have been missing for
        ``command_timeout_s``. Once they have been missing for ``controller_lost_s``,
        the controller is reported lost (ERROR); the torque stays the safe one.
        """
        now = time.perf_counter()
        if timeout > 0.0:
            self.command_timeouts += 1
        if self._missing_since is None:
            self._missing_since = now - timeout if since is None else since
            self._fault("command_timeout", f"no torque command for t={self.plant.t:.3f} s within "
                        f"{now - self._missing_since:.3g} s; safe mode: damping only "
                        f"({self._safe_damping():g} Nms/deg) instead of the last command "
                        f"{self._command:.2f} Nm")
        lost_s = self.get_parameter("controller_lost_s").value
        if now - self._missing_since >= lost_s and not self._controller_lost:
            self._controller_lost = True
            self._fault("controller_lost", f"no torque commands for {now - self._missing_since:.1f} s; "
                        "stepping in safe mode (damping only)", DiagnosticStatus.ERROR)
        return self.safe_torque()

    def _safe_damping(self) -> float:
        return self.get_parameter("safe_damping_nms_per_deg").value

    def safe_torque(self) -> float:
        """The motor driver's safe mode without a controller: ``-C * omega`` [Nm], C in Nms/deg.

        Damping only, on the drive's own (true) knee velocity of the last step,
        saturated at +-SAFE_TORQUE_LIMIT_NM: it brakes the shank, holds no angle
        and stores no energy, as the device's safe mode does.
        """
        torque = -self._safe_damping() * math.degrees(self._velocity)
        return max(-SAFE_TORQUE_LIMIT_NM, min(SAFE_TORQUE_LIMIT_NM, torque))

    def _run_realtime(self, executor: Executor, steps: int | None) -> None:
        """Publish a sample every period; step the physics as soon as its command is in.

        The step from sample k to k+1 holds the command that answers sample k
        over the period, as the motor does. Computing it when that command
        arrives, instead of at the next tick, leaves the controller the whole
        period less the publishing: stepping first took 0.39 ms of each 1 ms
        (p50, two shared cores), and most missed deadlines came from that. A
        command still missing at the tick is a missed deadline; the step then
        holds the last command, as before.
        """
        period = self.period_s
        next_step = time.perf_counter()
        while rclpy.ok() and (steps is None or self.plant.steps < steps or self._ahead is not None) \
                and not self._stop_now():
            sample = self._ahead if self._ahead is not None else self.plant.step(self.faults.actuate(
                self._held_torque(), self.plant.t))
            self._ahead = None
            self._publish(sample)
            published = time.perf_counter()
            self._publish_offset.add(published - next_step)
            answered = self._sample_ns
            tick, next_step = next_step, next_step + period
            more = (steps is None or self.plant.steps < steps) and not self._stop_now()
            while (remaining := next_step - time.perf_counter()) > 0.0:
                if self._ahead is None and more and self._command_ns == answered:
                    self._ahead = self.plant.step(self.faults.actuate(self._held_torque(), self.plant.t))
                    continue
                self._hot.spin_once(remaining)
            self._service(executor)
            if self._command_ns != answered:
                self.missed_deadlines += 1
                self._missed_windows.append((tick, published, next_step))
            if -remaining > period:
                resumed = time.perf_counter()  # overran by a whole period: do not try to catch up
                self._overruns.append((next_step, resumed))
                next_step = resumed
        # The answers still on their way to the last samples (a loaded controller lags by some)
        # are taken, and counted late or rejected, within command_timeout_s: the statistics
        # then account for the answers to every sample published.
        deadline = time.perf_counter() + self.get_parameter("command_timeout_s").value
        while rclpy.ok() and self._command_ns != self._sample_ns and time.perf_counter() < deadline:
            self._hot.spin_once(max(0.0, deadline - time.perf_counter()))

    def _held_torque(self) -> float:
        """Realtime: the latest command (the answer, or at a tick without it the last one); safe if missing."""
        silent = time.perf_counter() - self._last_command_at
        if silent >= self.get_parameter("command_timeout_s").value:
            return self._command_missing(0.0, since=self._last_command_at)  # reports once; the safe torque
        if self._missing_since is not None:
            self._missing_since, self._controller_lost = None, False
        return self._command

    def _wait_for_graph(self, executor: Executor) -> bool:
        wanted = {name.strip() for name in self.params["wait_for_nodes"].split(",") if name.strip()}
        deadline = time.monotonic() + self.params["startup_timeout_s"]
        while rclpy.ok():
            missing = self._not_ready(wanted)
            if not missing:
                break
            if time.monotonic() > deadline:
                self.get_logger().error(f"the graph was not ready within "
                                        f"{self.params['startup_timeout_s']:g} s: missing {'; '.join(missing)}")
                return False
            executor.spin_once(timeout_sec=0.05)
        settle = time.monotonic() + self.params["settle_s"]
        while rclpy.ok() and time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.05)
        return rclpy.ok()

    def _not_ready(self, wanted: set[str]) -> list[str]:
        """What the graph still lacks for the first step, in words (empty: ready)."""
        if not wanted:
            return []
        missing = [f"node {name}" for name in sorted(wanted - set(self.get_node_names()))]
        readers = {topic.name: [info.node_name for info in self.get_subscriptions_info_by_topic(topic.name)]
                   for topic in {t for topics in c.STREAM_READERS.values() for t in topics}}
        missing += [f"{name}'s subscription of {topic.name}" for name in sorted(wanted)
                    for topic in c.STREAM_READERS.get(name, ()) if name not in readers[topic.name]]
        # Only the waited nodes' readers count (an outside reader with an incompatible QoS never
        # matches), and someone must read the joint state.
        sensors = ((self._pub_joint, c.JOINT_STATE, 1), (self._pub_wrench, c.PYLON_WRENCH, 0))
        for sensor_pub, topic, least in sensors:
            waited = sum(name in wanted for name in readers[topic.name])
            matched = sensor_pub.get_subscription_count()
            if matched < max(waited, least):
                missing.append(f"matches of {topic.name} ({matched} of the waited nodes' {waited})")
        if self._command_sub.get_publisher_count() == 0:
            missing.append(f"a matched publisher of {c.TORQUE_COMMAND.name}")
        return missing

    def statistics(self) -> dict[str, float]:
        wall = time.perf_counter() - getattr(self, "_started", time.perf_counter())
        latency = self._latency
        # A realtime run stopped between a step and its tick has stepped one sample it never published.
        samples = self.plant.steps - (self._ahead is not None)
        sim_s = samples * self.plant.dt
        return {
            "mode": self.params["mode"],
            "samples": samples,
            "sim_s": sim_s,
            "wall_s": wall,
            "rtf": sim_s / wall if wall > 0 else math.nan,
            "rate_hz": samples / wall if wall > 0 else math.nan,
            "latency_p50_ms": latency.percentile_s(50) * 1e3,
            "latency_p99_ms": latency.percentile_s(99) * 1e3,
            "latency_max_ms": latency.max_s * 1e3,
            # realtime only (nan in lockstep): the period less this is the controller's budget
            "publish_offset_p50_ms": self._publish_offset.percentile_s(50) * 1e3,
            "publish_offset_p99_ms": self._publish_offset.percentile_s(99) * 1e3,
            "missed_deadlines": self.missed_deadlines,
            "command_timeouts": self.command_timeouts,
            "late_commands": self.late_commands,
            "rejected_commands": self.rejected_commands,
        }

    def _report(self) -> None:
        stats = self.statistics()
        windows = {name: list(kept) for name, kept in (("missed_windows", self._missed_windows),
                                                        ("overruns", self._overruns)) if kept}
        print(f"[{c.PLANT_NODE}] {stats['samples']} samples, {stats['sim_s']:.2f} sim s in "
              f"{stats['wall_s']:.2f} s "
              f"(RTF {stats['rtf']:.2f}); command timeouts {self.command_timeouts}, "
              f"missed deadlines {self.missed_deadlines}", file=sys.stderr)
        if self.params["stats_path"]:
            path = Path(self.params["stats_path"])
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps({**stats, **windows}, indent=2))

    def close(self) -> None:
        self.plant.close()


def main(args: list[str] | None = None) -> int:
    return run_node(c.PLANT_NODE, PlantNode, args)


if __name__ == "__main__":
    sys.exit(main())
