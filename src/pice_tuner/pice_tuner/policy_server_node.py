"""The ``pice_policy_server`` node: the four phases' PICE policies behind topics.

A thin wrapper of :class:`pice_tuner.policy_bank.PolicyBank`. Each
``/pice/request`` is served in the order of
:func:`pice_tuner.update_loop.serve_update`, which the in-process trial uses:
first every transition sample the request carries is recorded
(``bank.record(phase, sample, reset)``, which may update that phase's policy
after a batch of 15), then one action per phase is chosen
(``bank.act(phase, x[phase])``) and answered on ``/pice/action``. A request
whose index was already answered gets the same answer again and records
nothing (a repeated request never feeds a sample twice).

Every policy change is published on latched ``/pice/policy`` (late joiners
get the current policy). At start-up the bank is random (seeded), loaded from
``initial_policy`` or pre-trained offline on ``offline_data``; the
``/pice/retrain_offline`` service (std_srvs/Trigger) pre-trains again from
``offline_data`` or, where none is configured, from every sample received so far.

Persistence: with ``save_path`` set the bank is saved (atomically: a temporary
file, then a rename) after every answered request, before the answer goes out,
so after every policy update too, and on exit; the answers given so far go to
``<save_path>.answered.json``. A server restarted with the same ``save_path``
(and ``resume``) starts from that bank and still recognises the requests it
answered before it died: the ``impedance_update`` node re-sends the requests
it answered locally while the server was gone, and a request answered twice
never records its samples twice.

Requests are taken only from a publisher of ``request_publisher``
(impedance_update), by the publisher's GID (``node_support.SenderGuard``): a
forged request would feed the policies samples of a walk that never happened.
Another publisher is reported on ``/knee/fault``
(``pice_policy_server/foreign_publisher``) and ``/diagnostics``. A malformed
request is rejected, counted and logged and reported
(``pice_policy_server/rejected_message``) at most once a second, with the
count so far (``node_support.Rejections``): a flood costs a counter, not a log line each.

``/diagnostics`` (1 Hz, wall time): requests served and repeated, malformed
ones, foreign publishers and their requests refused, policy version, samples
recorded, learning phases.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from kneesim_core.codecs import CodecError, decode_request, encode_action, encode_policy, encode_status
from kneesim_core.node_support import (
    EXIT_OK,
    Diagnostics,
    GraphNode,
    Guarded,
    Param,
    Rejections,
    SenderGuard,
    StartupError,
    declare,
    publisher,
    run_node,
    spin_hot,
    subscription,
)
from kneesim_core.phases import IMPEDANCE_SHAPE, N_PHASES

from kneesim_core import contract as c
from pice_tuner.config import PRESETS, load_tuner_config
from pice_tuner.policy_bank import PolicyBank
from pice_tuner.samples import Sample, SampleSet

PARAMS = (
    Param("tuner_config", "", "tuner YAML ('' = the packaged preset tuner_preset)"),
    Param("tuner_preset", "seed", "packaged tuner preset when tuner_config is ''",
          choices=tuple(PRESETS)),
    Param("seed", 0, "seed of the random initial policies and the exploration noise", range=(0, 2**31 - 1)),
    Param("initial_policy", "", "policy bank .npz to start from ('' = random or offline_data)"),
    Param("offline_data", "", "pice-samples/1 .npz to pre-train on at start and on retrain_offline "
          "('' = retrain_offline trains on the samples received so far)"),
    Param("save_path", "", "save the bank here after every answered request and on exit ('' = do not)"),
    Param("resume", True, "start from save_path (and its answered requests) if it exists"),
    Param("request_publisher", c.UPDATE_NODE, "the only node whose requests are served ('' = any: tests and "
          "tools)"),
)


class PolicyServerNode(GraphNode):
    """Answers action requests with the PICE policies and learns from their samples."""

    def __init__(self) -> None:
        super().__init__(c.POLICY_NODE)
        p = declare(self, PARAMS)
        self.params = p
        # ConfigError (a bad file or preset): exit 2
        self.config = load_tuner_config(p["tuner_config"] or None,
                                        None if p["tuner_config"] else p["tuner_preset"])
        self._save = self._save_file(p["save_path"]) if p["save_path"] else None
        self._answered: dict[int, np.ndarray] = {}  # request index -> the action u sent for it
        try:
            if self._save is not None and p["resume"] and self._save.exists():
                self.bank = PolicyBank.load(self._save, self.config, seed=p["seed"])
                self._answered = self._load_answered()
                self.get_logger().info(f"resumed from {self._save}: policy version {self.bank.version}, "
                                       f"{len(self._answered)} requests answered before")
            elif p["initial_policy"]:
                self.bank = PolicyBank.load(p["initial_policy"], self.config, seed=p["seed"])
            else:
                self.bank = PolicyBank(self.config, seed=p["seed"])
                if p["offline_data"]:
                    self.bank.pretrain(SampleSet.load(p["offline_data"]))
        except (OSError, ValueError) as error:
            raise StartupError(f"policies: {error}") from None
        self.malformed = 0
        self.served = 0
        self.repeated = 0
        self._pub_action = publisher(self, c.PICE_ACTION)
        self._pub_policy = publisher(self, c.PICE_POLICY)
        self._pub_fault = publisher(self, c.FAULT)
        self.rejections = Rejections(self, self._publish_rejection)
        self.request_guard = SenderGuard(self, c.PICE_REQUEST, p["request_publisher"], self._foreign_publisher)
        subscription(self, c.PICE_REQUEST, Guarded(self.request_guard, self._on_request))
        self.create_service(c.msg_type(c.RETRAIN_SERVICE[1]), c.RETRAIN_SERVICE[0], self._on_retrain)
        self._publish_policy()
        self.diagnostics = Diagnostics(self, self._health)

    @staticmethod
    def _save_file(path: str) -> Path:
        return Path(path if path.endswith(".npz") else path + ".npz")

    def _answered_file(self) -> Path:
        return self._save.with_name(self._save.name + ".answered.json")

    def _load_answered(self) -> dict[int, np.ndarray]:
        path = self._answered_file()
        if not path.exists():
            return {}
        try:
            return {int(k): np.asarray(u, dtype=float).reshape(IMPEDANCE_SHAPE)
                    for k, u in json.loads(path.read_text()).items()}
        except (ValueError, TypeError) as error:
            raise StartupError(f"{path}: {error}") from None

    def _persist(self) -> None:
        """Write the bank and the answers atomically (temporary file, then rename)."""
        tmp = self._save.with_name(self._save.name + ".tmp.npz")
        self.bank.save(tmp)
        os.replace(tmp, self._save)
        tmp = self._answered_file().with_suffix(".tmp")
        tmp.write_text(json.dumps({str(k): u.tolist() for k, u in self._answered.items()}))
        os.replace(tmp, self._answered_file())

    def _on_request(self, msg) -> None:
        try:
            index, reset, x, samples = decode_request(msg)
        except CodecError as problem:
            self.malformed += 1
            self.rejections("message", f"malformed {c.PICE_REQUEST.name}: {problem}")
            return
        if index not in self._answered:
            version = self.bank.version
            for phase, x_before, u, g, x_next in zip(*samples, strict=True):
                sample = Sample(int(phase), x_before.copy(), u.copy(), float(g), x_next.copy())
                self.bank.record(int(phase), sample, reset=reset)
            u = np.array([self.bank.act(phase, x[phase]) for phase in range(N_PHASES)])
            self._answered[index] = u
            self.served += 1
            if self._save is not None:
                self._persist()  # before the answer: a server killed after it answered has saved
            if self.bank.version != version:
                self._publish_policy()
        else:
            self.repeated += 1
        self._pub_action.publish(encode_action(index, self._answered[index]))

    def _publish_rejection(self, kind: str, text: str) -> None:
        self._pub_fault.publish(encode_status(f"{c.POLICY_NODE}/{kind}", text,
                                              {"topic": c.PICE_REQUEST.name, "rejected": self.malformed},
                                              self.get_clock().now().to_msg(), DiagnosticStatus.WARN))

    def _foreign_publisher(self, message: str) -> None:
        self.get_logger().error(message)
        self._pub_fault.publish(encode_status(f"{c.POLICY_NODE}/foreign_publisher", message,
                                              {"topic": c.PICE_REQUEST.name}, self.get_clock().now().to_msg(),
                                              DiagnosticStatus.WARN))

    def run(self, executor) -> int:
        """Requests through HotTopics, which checks their publisher (see ``SenderGuard``); the
        executor (the retrain service, parameters, diagnostics) in between."""
        spin_hot(self, executor)
        return EXIT_OK

    def _on_retrain(self, request, response):
        """Offline PICE again: on ``offline_data``, or, where none is configured (the default
        launch), on every sample this server has received so far, collected on first use."""
        path = self.params["offline_data"]
        try:
            if path:
                data, source = SampleSet.load(path), path
            else:
                data = self.bank.training_data()
                source = f"the {len(data)} samples received so far"
        except (OSError, ValueError) as error:
            response.success, response.message = False, f"{path}: {error}"
            self.get_logger().error(response.message)
            return response
        if len(data.filter_valid()[0]) == 0:
            response.success = False
            response.message = "no offline_data configured and no samples received yet: nothing to train on"
            return response
        results = self.bank.pretrain(data)
        if self._save is not None:
            self._persist()
        self._publish_policy()
        response.success = True
        response.message = (f"retrained from {source}: iterations per phase "
                            f"{[r.iterations for r in results]}, version {self.bank.version}")
        self.get_logger().info(response.message)
        return response

    def _publish_policy(self) -> None:
        self._pub_policy.publish(encode_policy(self.bank.version, self.bank.snapshot()))

    def _health(self) -> tuple[bytes, str, dict]:
        guard = self.request_guard
        guard.check_graph()
        level, message = DiagnosticStatus.OK, f"serving, policy version {self.bank.version}"
        if guard.foreign_publishers:
            level, message = DiagnosticStatus.WARN, f"{guard.foreign_publishers} foreign publisher(s) on " \
                f"{c.PICE_REQUEST.name}"
        return level, message, {
            "requests_served": self.served, "requests_repeated": self.repeated,
            "request_rate_hz": self.diagnostics.rate("served", self.served),
            "malformed_requests": self.malformed, "policy_version": self.bank.version,
            "foreign_publishers": guard.foreign_publishers, "foreign_requests_refused": guard.refused,
            "learning_phases": str(np.flatnonzero(self.bank.learning).tolist()),
            "saving_to": str(self._save) if self._save is not None else "",
        }

    def close(self) -> None:
        if self._save is not None:
            self._persist()
            print(f"[{c.POLICY_NODE}] saved policies to {self._save}", file=sys.stderr)


def main(args: list[str] | None = None) -> int:
    return run_node(c.POLICY_NODE, PolicyServerNode, args)


if __name__ == "__main__":
    sys.exit(main())
