"""The ``impedance_update`` node: per-stride features, an impedance update every window.

A thin wrapper of :class:`pice_tuner.update_loop.ImpedanceUpdateLoop`, fed from
``/knee/fsm/state`` exactly as the in-process trial (``kneesim.sim.tuning``) feeds
it: every sample goes to a stride tracker, every closed stride to
:meth:`~ImpedanceUpdateLoop.on_stride`. What only a subscriber sees is measured
(:class:`~knee_fsm_ic.features.ReceivedStrides`): a gap longer than
``max_sample_gap_s`` discards the stride it falls in, the stream starting again
(a restarted plant) discards the stride in progress, and a first sample later
than that gap says the node joined late; each is logged, and counted in
``/diagnostics``. A request goes
to the policy server on ``/pice/request``; its ``/pice/action`` completes the
update (:meth:`~ImpedanceUpdateLoop.complete`), whose impedance goes to
``fsm_ic`` on ``/knee/impedance_command`` (queued there for the next heel
strike) and whose summary goes to ``/tuner/update``.

The trial's initial impedance (restored at a safety reset) is the one
``fsm_ic`` reports in force at start (latched ``/knee/impedance``), and each
update is clipped to the bounds fsm_ic enforces (latched
``/knee/impedance_bounds``, so the two cannot differ). Strides closed before both
have arrived are held and given to the loop when it starts, so the loop sees the
strides the fast path sees whatever the order of discovery. With ``stop_after_updates`` > 0 the node
ends after that many updates, or at the trial's end (success or cap), and
prints a summary: ``kneesim launch --updates N`` waits for that exit. With
``exit_at_trial_end`` false it prints the summary at the trial's end and stays up.

Without the policy server: the node holds the latest latched ``/pice/policy``.
A request that cannot reach the server (no subscriber matched when it is sent)
or is not answered within ``action_timeout_s`` (wall clock) is answered
locally with that policy's greedy action per phase (``GreedyPolicy`` on the
same H, the server's semantics minus its exploration noise), and the update
goes on. The request is kept until the server acknowledges it (answers its
index): it is re-sent, in order, every ``RESEND_S`` while the request topic
is matched and before any newer request, so that a restarted server records
its samples. The server records the samples of an index once (it persists
what it answered and repeats that answer), and an answer to an index that is
no longer open is ignored here, so no update is lost or applied twice.

Every ``/tuner/update`` says why an update reset (``reset_reason``: a peak error out
of range, or a phase missing from most strides of the window) and, at the update
that ends the trial, why it ended (``end_reason`` success, cap or infeasible, with
``end_message``). A window with a missing phase has no state to act on: it is
completed here as a reset, without a request to the policy server. Falls and the
time guard are the in-process trial's (``kneesim.sim.tuning``); in the graph the plant
reports a fall on ``/knee/fault``.

``/diagnostics`` (1 Hz, wall time): updates, local updates, requests
re-sent, policy version held, open request and its age, malformed messages,
first sample time, samples missed, strides discarded.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from knee_fsm_ic.features import DEFAULT_MAX_SAMPLE_GAP_S, ReceivedStrides, StrideFeatures, load_targets
from knee_fsm_ic.impedance import ImpedanceBounds, ImpedanceSet, Phase
from kneesim_core.codecs import (
    CodecError,
    Transitions,
    decode_action,
    decode_bounds,
    decode_impedance,
    decode_policy,
    encode_impedance_command,
    encode_request,
    encode_status,
    fsm_state_of_row,
)
from kneesim_core.node_support import (
    EXIT_OK,
    Decoded,
    Diagnostics,
    GraphNode,
    Param,
    declare,
    fsm_state_template,
    publisher,
    run_node,
    spin_hot,
    subscription,
)
from kneesim_core.phases import IMPEDANCE_SHAPE, N_PARAMS, N_PHASES
from rclpy.clock import Clock, ClockType
from rclpy.executors import Executor

from kneesim_core import contract as c
from pice_tuner.config import PRESETS, load_tuner_config
from pice_tuner.pice import GreedyPolicy
from pice_tuner.update_loop import ImpedanceUpdateLoop, UpdateRequest, UpdateResult

PARAMS = (
    Param("task", "treadmill", "walking task (its target features)", choices=("treadmill", "level_ground")),
    Param("tuner_config", "", "tuner YAML ('' = the packaged preset tuner_preset)"),
    Param("tuner_preset", "seed", "packaged tuner preset when tuner_config is ''",
          choices=tuple(PRESETS)),
    Param("max_updates", 135, "trial cap on impedance updates", range=(1, 100000)),
    Param("stop_after_updates", 0, "exit after this many updates (0 = at the trial's end only)",
          range=(0, 100000)),
    Param("exit_at_trial_end", True, "exit when the trial ends (success or cap); false: stay up without "
          "updating, for runs that outlast the trial (benchmarks/soak.py)"),
    Param("max_sample_gap_s", DEFAULT_MAX_SAMPLE_GAP_S, "a gap in /knee/fsm/state longer than this discards "
          "the stride it falls in (its features would be measured without those samples) [s]",
          range=(0.001, 10.0)),
    Param("action_timeout_s", 5.0, "act locally with the last policy when the policy server has not "
          "answered a request for this long (wall clock) [s]", range=(0.1, 600.0), read_only=False),
)
CHECK_S = 0.25  # period of the action-timeout check [s of wall time]
EARLY_STRIDES_KEPT = 100  # strides held for the loop before fsm_ic's impedance and bounds arrive
RESEND_S = 1.0  # period of re-sending requests the server has not acknowledged [s of wall time]
_PHASES = {float(p): p for p in Phase}


def _row_of(msg) -> tuple:
    return tuple(msg.data)


class UpdateNode(GraphNode):
    """Turns the controller's sample stream into impedance updates."""

    def __init__(self) -> None:
        super().__init__(c.UPDATE_NODE)
        p = declare(self, PARAMS)
        self.params = p
        # ConfigError (a bad file or preset): exit 2
        config = load_tuner_config(p["tuner_config"] or None,
                                   None if p["tuner_config"] else p["tuner_preset"])
        self.config = config.model_copy(
            update={"loop": config.loop.model_copy(update={"max_updates": p["max_updates"]})})
        self.targets = load_targets(p["task"])
        # From fsm_ic's latched topics: the bounds it enforces and its initial impedance.
        self.bounds: ImpedanceBounds | None = None
        self._initial: ImpedanceSet | None = None
        self.loop: ImpedanceUpdateLoop | None = None  # made when both have arrived
        self.stream = ReceivedStrides(max_gap_s=p["max_sample_gap_s"])
        # Closed before the loop could start; bounded, for an fsm_ic that never sends its impedance.
        self._early_strides: deque[StrideFeatures] = deque(maxlen=EARLY_STRIDES_KEPT)
        self._stream_logged = -math.inf
        self.results: list[UpdateResult] = []
        self._request: UpdateRequest | None = None
        self._requested_at = 0.0
        self._warned = False
        self.malformed = 0
        self._malformed_logged: dict[str, float] = {}
        self.done = False
        self._policies: list[GreedyPolicy] | None = None
        self.policy_version = -1
        self._unsent: dict[int, Any] = {}  # requests answered locally, by index, until the server answers them
        self._resent_at = 0.0
        self._server_matched = False
        self.local_updates = 0
        self.resent = 0

        self._pub_request = publisher(self, c.PICE_REQUEST)
        self._pub_command = publisher(self, c.IMPEDANCE_COMMAND)
        self._pub_update = publisher(self, c.TUNER_UPDATE)
        self._pub_fault = publisher(self, c.FAULT)
        subscription(self, c.IMPEDANCE, self._on_impedance)
        subscription(self, c.IMPEDANCE_BOUNDS, self._on_bounds)
        # The 1 kHz rows are read from their serialised form where fsm_ic's layout allows (see Decoded).
        subscription(self, c.FSM_STATE, Decoded(fsm_state_template(), _row_of, self._on_state))
        subscription(self, c.PICE_ACTION, self._on_action)
        subscription(self, c.PICE_POLICY, self._on_policy)
        self.create_timer(CHECK_S, self._check_action, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.diagnostics = Diagnostics(self, self._health)

    def _on_policy(self, msg) -> None:
        try:
            version, H = decode_policy(msg)
        except CodecError as problem:
            self._malformed(c.PICE_POLICY.name, str(problem))
            return
        pice = self.config.pice_config()
        if min(np.linalg.eigvalsh(0.5 * (h + h.T)).min() for h in H) < -1e-9:
            self._malformed(c.PICE_POLICY.name, "a Q matrix is not positive semi-definite")
            return
        self._policies = [GreedyPolicy(H[p], pice.n_x, pice.action_low, pice.action_high)
                          for p in range(N_PHASES)]
        self.policy_version = version
        self._resend()

    def _malformed(self, topic: str, what: str) -> None:
        """Count and log a rejected message: at most one line per topic and second (rclpy throttles per call
        site, which would let one topic's flood hide another's)."""
        self.malformed += 1
        now = time.monotonic()
        if now - self._malformed_logged.get(topic, -math.inf) >= 1.0:
            self._malformed_logged[topic] = now
            text = f"malformed {topic} message ({what}; {self.malformed} so far)"
            self.get_logger().warn(text)
            self._pub_fault.publish(encode_status(f"{c.UPDATE_NODE}/rejected_message", text,
                                                  {"topic": topic, "rejected": self.malformed},
                                                  self.get_clock().now().to_msg(), DiagnosticStatus.WARN))

    def _on_impedance(self, msg) -> None:
        try:
            impedance, _ = decode_impedance(msg)
        except CodecError as problem:
            self._malformed(c.IMPEDANCE.name, str(problem))
            return
        if self.loop is not None:
            return
        self._initial = ImpedanceSet.from_array(impedance)
        self._start_loop()

    def _on_bounds(self, msg) -> None:
        if self.loop is not None:
            return
        try:
            self.bounds = ImpedanceBounds.from_array(decode_bounds(msg))
        except ValueError as error:  # CodecError (the layout) or not bounds (low > high, K or C < 0)
            self._malformed(c.IMPEDANCE_BOUNDS.name, str(error))
            return
        self._start_loop()

    def _start_loop(self) -> None:
        """The update loop, once fsm_ic's bounds and initial impedance have both arrived."""
        if self.bounds is None or self._initial is None:
            return
        reason = self._initial.violation(self.bounds)
        if reason is not None:
            self._malformed(c.IMPEDANCE.name, f"initial impedance out of bounds: {reason}")
            self._initial = None
            return
        self.loop = ImpedanceUpdateLoop(self.config, self.targets, self._initial, self.bounds)
        self.get_logger().info(f"initial impedance from {c.FSM_NODE}: {self._initial.as_array().tolist()}, "
                               f"bounds {self.bounds.as_array().tolist()}"
                               + (f"; {len(self._early_strides)} strides closed before it"
                                  if self._early_strides else ""))
        early, self._early_strides = list(self._early_strides), deque()
        for stride in early:
            self._on_stride(stride)

    def _on_state(self, row: tuple) -> None:
        if self.done:
            return
        try:
            state = fsm_state_of_row(row)
        except CodecError as problem:
            self._malformed(c.FSM_STATE.name, str(problem))
            return
        s = self.stream
        first, voided = math.isnan(s.first_t), s.strides_discarded + s.restarts
        stride, notice = s.update(state.t, math.degrees(state.knee_angle), _PHASES.get(state.phase))
        if first and state.t > s.max_gap_s:
            notice = (f"joined {c.FSM_STATE.name} at t = {state.t:.3f} s: the samples before it were not "
                      "received, so strides count from the next heel strike")
        if notice:
            # A join or a voided stride is logged always (at most one a stride); short gaps, which a
            # stalled subscriber can see every few samples, at most once a second.
            self._stream_notice(notice, throttle=not first and s.strides_discarded + s.restarts == voided)
        if stride is None:
            return
        if self.loop is None:
            if len(self._early_strides) == EARLY_STRIDES_KEPT:
                self._stream_notice(f"no impedance from {c.FSM_NODE} after {EARLY_STRIDES_KEPT} strides: "
                                    "the oldest held stride is dropped", throttle=True)
            self._early_strides.append(stride)
        else:
            self._on_stride(stride)

    def _on_stride(self, stride: StrideFeatures) -> None:
        request = self.loop.on_stride(stride)
        if request is not None:
            self._send(request)

    def _stream_notice(self, notice: str, throttle: bool) -> None:
        """Log what was wrong with the sample stream (``throttle``: at most one line a second)."""
        now = time.monotonic()
        if not throttle or now - self._stream_logged >= 1.0:
            self._stream_logged = now
            s = self.stream
            self.get_logger().warn(f"{notice} ({s.samples_missed} samples missed, {s.strides_discarded} "
                                   f"strides discarded, {s.restarts} restarts so far)")

    def _send(self, request: UpdateRequest) -> None:
        if not np.isfinite(request.x).all():
            # A phase missing from most strides: a safety reset with no state to act on and no
            # samples, so nothing for the policy server (which refuses a non-finite state).
            self._request = request
            self._complete(request, np.zeros(IMPEDANCE_SHAPE))
            return
        msg = encode_request(request.index, request.reset, request.x, Transitions.from_samples(request.samples))
        self._request, self._requested_at, self._warned = request, time.monotonic(), False
        self._request_msg = msg
        self._server_matched = self._pub_request.get_subscription_count() > 0
        if self._server_matched:
            self._resend()  # older requests first: the server records samples in order
        self._pub_request.publish(msg)
        if not self._server_matched:
            self._act_locally("the policy server is not in the graph")

    def _act_locally(self, why: str) -> None:
        """Complete the open request with the last policy's greedy actions; keep it for the server."""
        request = self._request
        if self._policies is None:
            if not self._warned:
                self._warned = True
                self.get_logger().warn(f"update {request.index}: {why}, and no policy is known yet; waiting")
            return
        x = np.asarray(request.x, dtype=float)
        u = np.array([self._policies[p](x[p]) if np.isfinite(x[p]).all() else np.zeros(N_PARAMS)
                      for p in range(N_PHASES)])
        self._unsent[request.index] = self._request_msg
        self.local_updates += 1
        self.get_logger().warn(f"update {request.index}: {why}; acting locally with policy version "
                               f"{self.policy_version} ({self.local_updates} local updates)")
        self._complete(request, u)

    def _resend(self) -> None:
        """Re-send the requests not acknowledged yet, oldest first, and an open one never delivered."""
        if self._pub_request.get_subscription_count() == 0:
            return
        self._resent_at = time.monotonic()
        for msg in self._unsent.values():
            self._pub_request.publish(msg)
        self.resent += len(self._unsent)
        if self._request is not None and not self._server_matched:
            self._server_matched = True
            self._requested_at = time.monotonic()
            self._pub_request.publish(self._request_msg)

    def _on_action(self, msg) -> None:
        request = self._request
        try:
            index, u = decode_action(msg)
        except CodecError as problem:
            self._malformed(c.PICE_ACTION.name, str(problem))
            return
        if self._unsent.pop(index, None) is not None:
            self.get_logger().info(f"policy server acknowledged request {index} (answered locally); "
                                   f"{len(self._unsent)} left")
            return
        if request is None or index != request.index:
            return  # not an answer to the open request (late duplicate)
        self._complete(request, u)

    def _complete(self, request: UpdateRequest, u: np.ndarray) -> None:
        self._request = None
        result = self.loop.complete(request, u)
        self.results.append(result)
        self._pub_command.publish(encode_impedance_command(result.impedance, result.index))
        kind = f"end: {result.end_reason}" if result.end_reason else "reset" if result.reset else "update"
        self._pub_update.publish(encode_status(c.UPDATE_STATUS, kind, summary_values(result)))
        self.get_logger().info(
            f"update {result.index}: |peak error| {np.abs(result.errors[:, 0]).round(2).tolist()} deg, "
            f"cost {result.cost.sum():.4f}{f', safety reset: {result.reset_reason}' if result.reset else ''}"
            f"{f', trial ended: {result.end_reason}: {result.end_message}' if result.end_reason else ''}")
        stop = self.params["stop_after_updates"]
        if (result.finished and self.params["exit_at_trial_end"]) or (stop and len(self.results) >= stop):
            self.done = True
        elif result.finished:
            print(summary_text(self.results, self.loop, self.stream), flush=True)

    def _check_action(self) -> None:
        undelivered = self._request is not None and not self._server_matched
        if (self._unsent or undelivered) and time.monotonic() - self._resent_at > RESEND_S:
            self._resend()
        if self._request is None:
            return
        waited = time.monotonic() - self._requested_at
        if waited > self.get_parameter("action_timeout_s").value:
            self._act_locally(f"no action from {c.POLICY_NODE} within {waited:.1f} s")

    def _health(self) -> tuple[bytes, str, dict]:
        waiting = time.monotonic() - self._requested_at if self._request is not None else 0.0
        if self._unsent:
            level, message = DiagnosticStatus.WARN, f"policy server gone: {len(self._unsent)} local update(s)"
        else:
            level, message = DiagnosticStatus.OK, f"{len(self.results)} updates"
        return level, message, {
            "updates": len(self.results), "local_updates": self.local_updates, "requests_resent": self.resent,
            "requests_unsent": len(self._unsent), "policy_version": self.policy_version,
            "open_request": self._request.index if self._request is not None else -1,
            "open_request_age_s": waiting, "malformed_messages": self.malformed,
            "strides": self.loop.counters.strides if self.loop is not None else 0,
            "first_sample_t": self.stream.first_t, "samples_missed": self.stream.samples_missed,
            "strides_discarded": self.stream.strides_discarded, "stream_restarts": self.stream.restarts,
        }

    def run(self, executor: Executor) -> int:
        spin_hot(self, executor, done=lambda: self.done)
        if self.done:
            # Let the last command and summary reach their subscribers before exiting.
            end = time.monotonic() + 0.5
            while rclpy.ok() and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            print(summary_text(self.results, self.loop, self.stream), flush=True)
        return EXIT_OK


def summary_values(result: UpdateResult) -> dict[str, str]:
    """The ``/tuner/update`` key-values of one update (arrays as lists, SI or the controller's units)."""
    return {
        "index": str(result.index), "t": repr(result.t),
        "P_deg": str(result.P.round(4).tolist()), "D_fraction": str(result.D.round(4).tolist()),
        "x": str(result.x.round(5).tolist()), "cost": str(result.cost.round(6).tolist()),
        "action": str(result.u.round(6).tolist()), "impedance": str(result.impedance.round(6).tolist()),
        "reset": str(result.reset), "success": str(result.success),
        "reset_reason": result.reset_reason, "end_reason": result.end_reason,
        "end_message": result.end_message,
    }


def summary_text(results: list[UpdateResult], loop: ImpedanceUpdateLoop | None,
                 stream: ReceivedStrides | None = None) -> str:
    """The final summary printed on exit."""
    if not results:
        return "tuning summary: no impedance update was made"
    last = results[-1]
    lines = [
        f"tuning summary: {len(results)} updates, {sum(r.reset for r in results)} safety resets, "
        f"success {last.success}",
        f"  ended: {last.end_reason or 'not finished (stopped after the updates asked for)'}"
        f"{f': {last.end_message}' if last.end_message else ''}",
        f"  final |peak error| [deg]: {np.abs(last.errors[:, 0]).round(2).tolist()}",
        f"  final |duration error| [fraction]: {np.abs(last.errors[:, 1]).round(3).tolist()}",
        f"  final impedance [K Nm/deg, theta_e deg, C Nms/deg]: {last.impedance.round(4).tolist()}",
    ]
    if loop is not None:
        c_ = loop.counters
        lines.append(f"  strides {c_.strides}, invalid {c_.invalid}, windows discarded {c_.windows_discarded}, "
                     f"resets for a missing phase {c_.missing_phase_resets}")
    if stream is not None:
        lines.append(f"  sample stream: first sample at t = {stream.first_t:.3f} s, {stream.samples_missed} "
                     f"samples missed, {stream.strides_discarded} strides discarded, "
                     f"{stream.restarts} restarts")
    return "\n".join(lines)


def main(args: list[str] | None = None) -> int:
    return run_node(c.UPDATE_NODE, UpdateNode, args)


if __name__ == "__main__":
    sys.exit(main())
