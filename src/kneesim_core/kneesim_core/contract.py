"""The ROS graph's contract: topic names, message types, QoS, array layouts and units.

Every node, tool and test of the graph takes its names from here, and the
README table is generated from :data:`TOPICS` (``python -m kneesim_core.contract
--markdown``). This module imports no rclpy at module level, so that plain
Python code (the fast in-process loop, bag tools) can use the layouts too:
message types are named as strings and resolved by :func:`msg_type`, and QoS
is a small dataclass turned into an rclpy ``QoSProfile`` by :func:`qos_profile`.

Units are SI on every topic (rad, rad/s, N, Nm, s) except the impedance
arrays, which carry the controller's own units (K [Nm/deg], theta_e [deg],
C [Nms/deg]; see ``knee_fsm_ic.impedance``).

Every message on a contract topic can be counted: messages with a header carry
the sample time in ``header.stamp``; Float64MultiArray topics carry a stamp or
an index as documented in their layout.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from dataclasses import dataclass
from typing import Any

from kneesim_core.phases import N_PARAMS, N_PHASES, STATE_DIM

# Node names (and the console scripts that start them, see pyproject.toml).
PLANT_NODE = "plant"
FSM_NODE = "fsm_ic"
UPDATE_NODE = "impedance_update"
POLICY_NODE = "pice_policy_server"
RECORDER_NODE = "recorder"

JOINT_NAME = "knee_prosthetic"
WRENCH_FRAME = "pylon"
DEFAULT_RATE_HZ = 1000.0
DISCOVERY_RANGE = "LOCALHOST"  # ROS_AUTOMATIC_DISCOVERY_RANGE default of every process we start

SAFE_PHASE_NAME = "SAFE"
SAFE_PHASE_CODE = -1  # the phase field of /knee/fsm/state in safe mode

# /knee/fsm/state: one sample per message, in this order.
FSM_STATE_FIELDS = ("stamp_s", "knee_angle_rad", "knee_velocity_rad_s", "pylon_load_n", "torque_nm", "phase")
# /knee/impedance and /knee/impedance_command: phase-major (4 x 3), then (command only) the update index.
IMPEDANCE_DIMS = (("phase", N_PHASES), ("param", N_PARAMS))
IMPEDANCE_PARAMS = ("K_nm_per_deg", "theta_e_deg", "C_nms_per_deg")
# /knee/impedance_bounds: low and high of each parameter, the same for every phase.
BOUNDS_DIMS = (("bound", 2), ("param", N_PARAMS))
# /pice/action: [update index, u (4 x 3)], u the per-phase increments of [K, theta_e, C].
ACTION_DIMS = (("phase", N_PHASES), ("param", N_PARAMS))
# /pice/request: [update index, reset (0/1), x (4 x 2), samples (n x 9)], a sample being
# [phase, x (2), u (3), g, x_next (2)] of one completed transition; reset tells the policy
# server that the update is a safety reset (PolicyBank.record(..., reset=...)).
STATE_DIMS = (("phase", N_PHASES), ("feature", STATE_DIM))
SAMPLE_FIELDS = ("phase", "x0", "x1", "u_K", "u_theta_e", "u_C", "g", "x_next0", "x_next1")
# /pice/policy: [version, H (4 x 5 x 5)].
POLICY_DIMS = (("phase", N_PHASES), ("row", STATE_DIM + N_PARAMS), ("col", STATE_DIM + N_PARAMS))

GAIT_EVENT_STATUS = "fsm_ic/gait_event"
TRUTH_EVENT_STATUS = "plant/ground_truth"
UPDATE_STATUS = "impedance_update/update"


# History depth of the per-sample topics: 10 s at 1 kHz. Reliable keep-last drops what a
# subscriber has not taken once the depth is exceeded; 1000 (1 s) was exceeded by the
# test subscriber on a 2-core machine loaded by other jobs, so the no-loss guarantee gets
# a 10 s margin against stalls.
SAMPLE_DEPTH = 10000


@dataclass(frozen=True, slots=True)
class Qos:
    """A QoS profile in words: reliability, durability and history depth (keep last)."""

    depth: int
    reliable: bool = True
    transient_local: bool = False

    def __str__(self) -> str:
        durability = f"{'transient_local depth' if self.transient_local else 'keep_last'} {self.depth}"
        return f"{'reliable' if self.reliable else 'best_effort'}, {durability}"


@dataclass(frozen=True, slots=True)
class Topic:
    """One topic of the graph.

    Attributes
    ----------
    name, type : str
        ROS name and message type (``pkg/msg/Name``).
    qos : Qos
        Profile of every publisher and subscription.
    route : str
        Who publishes and who subscribes, for the table.
    content : str
        What the message holds, with units.
    rate : str
        Nominal rate: ``"sample"`` (one per plant sample), ``"clock"`` (one per
        ``clock_decimation`` samples), ``"stride"``, ``"update"``, ``"event"``,
        ``"diagnostics"`` (about 1 Hz of wall time per node).
    """

    name: str
    type: str
    qos: Qos
    route: str
    content: str
    rate: str = "event"


CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock", Qos(100), "plant -> all",
              "sim time, one per clock_decimation samples", "clock")
JOINT_STATE = Topic("/knee/joint_state", "sensor_msgs/msg/JointState", Qos(SAMPLE_DEPTH),
                    "plant -> fsm_ic, recorder",
                    "name [knee_prosthetic], position [rad], velocity [rad/s], effort [Nm measured]; "
                    "header.stamp = sample time", "sample")
PYLON_WRENCH = Topic("/knee/pylon_wrench", "geometry_msgs/msg/WrenchStamped", Qos(SAMPLE_DEPTH),
                     "plant -> fsm_ic",
                     "wrench.force.z = axial pylon load [N], compression positive; frame_id pylon; "
                     "same stamp as the joint state of that sample", "sample")
TORQUE_COMMAND = Topic("/knee/torque_command", "sensor_msgs/msg/JointState", Qos(SAMPLE_DEPTH),
                       "fsm_ic -> plant",
                       "name [knee_prosthetic], effort [Nm]; header.stamp = stamp of the sample it answers",
                       "sample")
FSM_STATE = Topic("/knee/fsm/state", "std_msgs/msg/Float64MultiArray", Qos(SAMPLE_DEPTH),
                  "fsm_ic -> impedance_update",
                  "per sample, dim field: " + ", ".join(FSM_STATE_FIELDS)
                  + " (0..3, -1 safe mode)", "sample")
PHASE = Topic("/knee/phase", "std_msgs/msg/String", Qos(1, transient_local=True), "fsm_ic",
              "phase name on change (STF/STE/SWF/SWE/SAFE)")
GAIT_EVENT = Topic("/knee/gait_event", "diagnostic_msgs/msg/DiagnosticArray", Qos(100), "fsm_ic",
                   "one status per transition, name fsm_ic/gait_event, message SWE->STF; values t, from, to, "
                   "belief, conflict, stride, <source>.m_T/m_N/m_Theta")
IMPEDANCE = Topic("/knee/impedance", "std_msgs/msg/Float64MultiArray", Qos(1, transient_local=True),
                  "fsm_ic -> impedance_update",
                  "impedance in force, dims phase(4) x param(3): K [Nm/deg], theta_e [deg], C [Nms/deg], "
                  "then the update index that set it (-1 initial)")
# transient_local: whoever starts later (impedance_update) still receives the bounds.
IMPEDANCE_BOUNDS = Topic("/knee/impedance_bounds", "std_msgs/msg/Float64MultiArray",
                         Qos(1, transient_local=True), "fsm_ic -> impedance_update",
                         "the bounds fsm_ic enforces on every impedance set, dims bound(2: low, high) x "
                         "param(3): K [Nm/deg], theta_e [deg], C [Nms/deg]; the update node clips to them")
# transient_local: a restarted fsm_ic receives the recent commands, and so the impedance in force.
IMPEDANCE_COMMAND = Topic("/knee/impedance_command", "std_msgs/msg/Float64MultiArray",
                          Qos(10, transient_local=True), "impedance_update -> fsm_ic",
                          "layout of /knee/impedance plus a trailing update index; validated against the "
                          "bounds, queued for the next heel strike, refusals logged with the reason; a "
                          "restarted fsm_ic puts the latched ones in force at once", "update")
FAULT = Topic("/knee/fault", "diagnostic_msgs/msg/DiagnosticArray", Qos(100),
              "fsm_ic, plant, impedance_update, pice_policy_server",
              "faults: timeout, sensor, rejected sample/update/message (with the reason), foreign_publisher, "
              "command timeout (safe torque), watchdog (ERROR tripped, OK recovered), plant_restart, joined, "
              "fault_injected/fault_cleared")
TRUTH_EVENT = Topic("/ground_truth/gait_event", "diagnostic_msgs/msg/DiagnosticArray", Qos(100), "plant",
                    "evaluation only: heel_strike / toe_off of the prosthetic foot, value t", "stride")
TUNER_UPDATE = Topic("/tuner/update", "diagnostic_msgs/msg/DiagnosticArray", Qos(10, transient_local=True),
                     "impedance_update", "one per update (message update, reset or end: REASON): index, P, D, "
                     "x, cost, action, new impedance, reset, success, reset_reason, end_reason "
                     "(success, cap, infeasible; empty while the trial runs), end_message", "update")
PICE_REQUEST = Topic("/pice/request", "std_msgs/msg/Float64MultiArray", Qos(10),
                     "impedance_update -> pice_policy_server",
                     "update index, reset (0/1), x (4x2), then the transition samples completed by this "
                     "window (n x 9: "
                     + ", ".join(SAMPLE_FIELDS) + ")", "update")
PICE_ACTION = Topic("/pice/action", "std_msgs/msg/Float64MultiArray", Qos(10),
                    "pice_policy_server -> impedance_update", "update index, u (4x3)", "update")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", Qos(10), "every node",
                    "health, ~1 Hz of wall time per node (status name = node), stamped with sim time: "
                    "loop rate [Hz], latency, fault state, counters (ROS convention, shown by kneesim "
                    "topic echo)", "diagnostics")
PICE_POLICY = Topic("/pice/policy", "std_msgs/msg/Float64MultiArray", Qos(1, transient_local=True),
                    "pice_policy_server -> impedance_update", "version, H (4x5x5)")

TOPICS = (CLOCK, JOINT_STATE, PYLON_WRENCH, TORQUE_COMMAND, FSM_STATE, PHASE, GAIT_EVENT, IMPEDANCE,
          IMPEDANCE_BOUNDS, IMPEDANCE_COMMAND, FAULT, TRUTH_EVENT, TUNER_UPDATE, PICE_REQUEST, PICE_ACTION,
          PICE_POLICY, DIAGNOSTICS)
# The streams each node must be subscribed to, as the plant sees the graph, before the plant's first
# step. A volatile topic's messages published before a reader matched are lost to that reader, and one
# stride the update node missed at the start shifted every update window after it (issue 26: the
# lockstep graph's first update then differed from the fast path's in every phase).
STREAM_READERS = {
    FSM_NODE: (JOINT_STATE, PYLON_WRENCH),
    UPDATE_NODE: (FSM_STATE,),
    RECORDER_NODE: tuple(topic for topic in TOPICS if topic.rate == "sample"),
}
RETRAIN_SERVICE = ("/pice/retrain_offline", "std_srvs/srv/Trigger", "-> pice_policy_server",
                   "retrain offline from offline_data, or else from the samples received so far")
# What the plant's two sensor topics are called when a bag is replayed into fsm_ic.
SENSOR_TOPICS = (JOINT_STATE.name, PYLON_WRENCH.name)


def msg_type(name: str) -> Any:
    """The message (or service) class of ``"pkg/msg/Name"`` or ``"pkg/srv/Name"``, imported on demand."""
    package, kind, cls = name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), cls)


def qos_profile(qos: Qos) -> Any:
    """The rclpy ``QoSProfile`` of a :class:`Qos` (imports rclpy)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        depth=qos.depth,
        history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE if qos.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if qos.transient_local else DurabilityPolicy.VOLATILE,
    )


def stamp_of(t: float) -> tuple[int, int]:
    """``(sec, nanosec)`` of a time [s] >= 0, rounded to the nanosecond."""
    ns = round(t * 1e9)
    return ns // 1_000_000_000, ns % 1_000_000_000


def time_of(sec: int, nanosec: int, period_s: float) -> float:
    """Sample time [s] of a stamp, bit-identical to the plant's ``k * period_s``.

    The plant's clock is ``k * dt`` for an integer step ``k``; a stamp that is a
    whole number of periods is mapped back to exactly that double, so a controller
    fed over DDS sees the same times as one fed in process. Other stamps (e.g.
    a real device's) are converted plainly.
    """
    ns = sec * 1_000_000_000 + nanosec
    k = round(ns * 1e-9 / period_s)
    if abs(k * period_s * 1e9 - ns) < 1.0:
        return k * period_s
    return ns * 1e-9


def markdown_table() -> str:
    """The README table of the contract, one row per topic and the service, with each structured
    topic's encode/decode pair (:data:`kneesim_core.codecs.CODECS`)."""
    from kneesim_core.codecs import CODECS  # the codecs build on this module's layouts

    rows = ["| topic | type | from -> to | QoS | content (SI) | codec (`kneesim_core.codecs`) |",
            "|---|---|---|---|---|---|"]
    for topic in TOPICS:
        short = topic.type.replace("/msg/", "/")
        pair = " / ".join(f"`{f.__name__}`" for f in CODECS[topic.name]) if topic.name in CODECS else ""
        rows.append(f"| {topic.name} | {short} | {topic.route} | {topic.qos} | {topic.content} | {pair} |")
    name, kind, route, content = RETRAIN_SERVICE
    rows.append(f"| {name} (service) | {kind.replace('/srv/', '/')} | {route} | | {content} | |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m kneesim_core.contract",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--markdown", action="store_true", help="print the README table")
    args = parser.parse_args(argv)
    if args.markdown:
        print(markdown_table())
    else:
        for topic in TOPICS:
            print(f"{topic.name:28s} {topic.type:40s} {topic.qos}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
