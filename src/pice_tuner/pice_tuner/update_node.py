"""The ``impedance_update`` node: per-stride features, an impedance update every window.

A thin wrapper of :class:`pice_tuner.update_loop.ImpedanceUpdateLoop`, fed from
``/knee/fsm/state`` exactly as the in-process trial (``kneesim.tuning``) feeds
it: every sample goes to a :class:`~knee_fsm_ic.features.StrideFeatureTracker`,
every closed stride to :meth:`~ImpedanceUpdateLoop.on_stride`. A request goes
to the policy server on ``/pice/request``; its ``/pice/action`` completes the
update (:meth:`~ImpedanceUpdateLoop.complete`), whose impedance goes to
``fsm_ic`` on ``/knee/impedance_command`` (queued there for the next heel
strike) and whose summary goes to ``/tuner/update``.

The trial's initial impedance (restored at a safety reset) is the one
``fsm_ic`` reports in force at start (latched ``/knee/impedance``); samples
before it has arrived are not used. With ``stop_after_updates`` > 0 the node
ends after that many updates, or at the trial's end (success or cap), and
prints a summary: ``kneesim launch --updates N`` waits for that exit.
"""

from __future__ import annotations

import math
import sys
import time
from array import array

import numpy as np
import rclpy
from gait_sim.node_support import (
    EXIT_OK,
    Param,
    declare,
    diagnostic,
    multiarray,
    publisher,
    run_node,
    spin_hot,
    subscription,
)
from knee_fsm_ic.features import StrideFeatureTracker, load_targets
from knee_fsm_ic.impedance import ImpedanceSet, Phase
from knee_fsm_ic.settings import load_controller_config
from rclpy.clock import Clock, ClockType
from rclpy.executors import Executor
from rclpy.node import Node

from gait_sim import contract as c
from pice_tuner.config import load_tuner_config
from pice_tuner.update_loop import ImpedanceUpdateLoop, UpdateRequest, UpdateResult

PARAMS = (
    Param("task", "treadmill", "walking task (its target features)", choices=("treadmill", "level_ground")),
    Param("tuner_config", "", "tuner YAML ('' = the packaged config/tuner.yaml)"),
    Param("controller_config", "", "controller YAML for the impedance bounds ('' = packaged)"),
    Param("max_updates", 135, "trial cap on impedance updates", range=(1, 100000)),
    Param("stop_after_updates", 0, "exit after this many updates (0 = at the trial's end only)",
          range=(0, 100000)),
    Param("action_timeout_s", 5.0, "warn when the policy server has not answered a request for this long "
          "(wall clock) [s]", range=(0.1, 600.0), read_only=False),
)
_PHASES = {float(p): p for p in Phase}


class UpdateNode(Node):
    """Turns the controller's sample stream into impedance updates."""

    def __init__(self) -> None:
        super().__init__(c.UPDATE_NODE)
        p = declare(self, PARAMS)
        self.params = p
        config = load_tuner_config(p["tuner_config"] or None)  # ConfigError: exit 2
        self.config = config.model_copy(
            update={"loop": config.loop.model_copy(update={"max_updates": p["max_updates"]})})
        self.targets = load_targets(p["task"])
        self.bounds = load_controller_config(p["controller_config"] or None).impedance_bounds.to_bounds()
        self.loop: ImpedanceUpdateLoop | None = None  # made when fsm_ic's initial impedance arrives
        self.tracker = StrideFeatureTracker()
        self.results: list[UpdateResult] = []
        self._request: UpdateRequest | None = None
        self._requested_at = 0.0
        self._warned = False
        self.malformed = 0
        self.done = False

        self._pub_request = publisher(self, c.PICE_REQUEST)
        self._pub_command = publisher(self, c.IMPEDANCE_COMMAND)
        self._pub_update = publisher(self, c.TUNER_UPDATE)
        subscription(self, c.IMPEDANCE, self._on_impedance)
        subscription(self, c.FSM_STATE, self._on_state)
        subscription(self, c.PICE_ACTION, self._on_action)
        self._command = multiarray(c.IMPEDANCE_DIMS, extra=1)
        self.create_timer(1.0, self._check_action, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_impedance(self, msg) -> None:
        if self.loop is not None or len(msg.data) != 13:
            return
        initial = ImpedanceSet.from_array(np.asarray(msg.data[:12]).reshape(4, 3))
        self.loop = ImpedanceUpdateLoop(self.config, self.targets, initial, self.bounds)
        self.get_logger().info(f"initial impedance from {c.FSM_NODE}: {initial.as_array().tolist()}")

    def _on_state(self, msg) -> None:
        data = msg.data
        if self.loop is None or self.done:
            return
        if len(data) != len(c.FSM_STATE_FIELDS):
            self.malformed += 1
            self.get_logger().warn(f"malformed {c.FSM_STATE.name} message ({len(data)} values; "
                                   f"{self.malformed} so far)", throttle_duration_sec=1.0)
            return
        t, angle, _, _, _, phase = data
        stride = self.tracker.update(t, math.degrees(angle), _PHASES.get(phase))
        if stride is None:
            return
        request = self.loop.on_stride(stride)
        if request is not None:
            self._send(request)

    def _send(self, request: UpdateRequest) -> None:
        rows = [[phase, *s.x, *s.u, s.g, *s.x_next] for phase, s in request.samples]
        msg = multiarray(c.STATE_DIMS, leading=2, extra=len(rows) * len(c.SAMPLE_FIELDS))
        msg.data = array("d", [request.index, float(request.reset), *request.x.ravel(),
                               *np.ravel(rows)])
        self._request, self._requested_at, self._warned = request, time.monotonic(), False
        self._pub_request.publish(msg)

    def _on_action(self, msg) -> None:
        request = self._request
        data = np.asarray(msg.data, dtype=float)
        if request is None or data.size != 13 or data[0] != request.index:
            return  # not an answer to the open request (late duplicate or malformed)
        self._request = None
        result = self.loop.complete(request, data[1:].reshape(4, 3))
        self.results.append(result)
        self._command.data = array("d", [*result.impedance.ravel(), float(result.index)])
        self._pub_command.publish(self._command)
        self._pub_update.publish(diagnostic(c.UPDATE_STATUS, "reset" if result.reset else "update",
                                            summary_values(result)))
        self.get_logger().info(
            f"update {result.index}: |peak error| {np.abs(result.errors[:, 0]).round(2).tolist()} deg, "
            f"cost {result.cost.sum():.4f}{', safety reset' if result.reset else ''}"
            f"{', success' if result.success else ''}")
        stop = self.params["stop_after_updates"]
        if result.finished or (stop and len(self.results) >= stop):
            self.done = True

    def _check_action(self) -> None:
        if (self._request is not None and not self._warned
                and time.monotonic() - self._requested_at > self.get_parameter("action_timeout_s").value):
            self._warned = True
            self.get_logger().warn(f"no action from {c.POLICY_NODE} for update {self._request.index} yet; "
                                   "waiting")

    def run(self, executor: Executor) -> int:
        spin_hot(self, executor, done=lambda: self.done)
        if self.done:
            # Let the last command and summary reach their subscribers before exiting.
            end = time.monotonic() + 0.5
            while rclpy.ok() and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            print(summary_text(self.results, self.loop), flush=True)
        return EXIT_OK


def summary_values(result: UpdateResult) -> dict[str, str]:
    """The ``/tuner/update`` key-values of one update (arrays as lists, SI or the controller's units)."""
    return {
        "index": str(result.index), "t": repr(result.t),
        "P_deg": str(result.P.round(4).tolist()), "D_fraction": str(result.D.round(4).tolist()),
        "x": str(result.x.round(5).tolist()), "cost": str(result.cost.round(6).tolist()),
        "action": str(result.u.round(6).tolist()), "impedance": str(result.impedance.round(6).tolist()),
        "reset": str(result.reset), "success": str(result.success),
    }


def summary_text(results: list[UpdateResult], loop: ImpedanceUpdateLoop | None) -> str:
    """The final summary printed on exit."""
    if not results:
        return "tuning summary: no impedance update was made"
    last = results[-1]
    lines = [
        f"tuning summary: {len(results)} updates, {sum(r.reset for r in results)} safety resets, "
        f"success {last.success}",
        f"  final |peak error| [deg]: {np.abs(last.errors[:, 0]).round(2).tolist()}",
        f"  final |duration error| [fraction]: {np.abs(last.errors[:, 1]).round(3).tolist()}",
        f"  final impedance [K Nm/deg, theta_e deg, C Nms/deg]: {last.impedance.round(4).tolist()}",
    ]
    if loop is not None:
        c_ = loop.counters
        lines.append(f"  strides {c_.strides}, invalid {c_.invalid}, windows discarded {c_.windows_discarded}")
    return "\n".join(lines)


def main(args: list[str] | None = None) -> int:
    return run_node(c.UPDATE_NODE, UpdateNode, args)


if __name__ == "__main__":
    sys.exit(main())
