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
``offline_data``. With ``save_path`` set the bank is saved on exit.
"""

from __future__ import annotations

import sys
from array import array

import numpy as np
from gait_sim.node_support import Param, StartupError, declare, multiarray, publisher, run_node, subscription
from rclpy.node import Node

from gait_sim import contract as c
from pice_tuner.config import load_tuner_config
from pice_tuner.policy_bank import PolicyBank
from pice_tuner.samples import Sample, SampleSet

PARAMS = (
    Param("tuner_config", "", "tuner YAML ('' = the packaged config/tuner.yaml)"),
    Param("seed", 0, "seed of the random initial policies and the exploration noise", range=(0, 2**31 - 1)),
    Param("initial_policy", "", "policy bank .npz to start from ('' = random or offline_data)"),
    Param("offline_data", "", "pice-samples/1 .npz to pre-train on at start and on retrain_offline"),
    Param("save_path", "", "save the bank here on exit ('' = do not)"),
)
_WIDTH = len(c.SAMPLE_FIELDS)


class PolicyServerNode(Node):
    """Answers action requests with the PICE policies and learns from their samples."""

    def __init__(self) -> None:
        super().__init__(c.POLICY_NODE)
        p = declare(self, PARAMS)
        self.params = p
        self.config = load_tuner_config(p["tuner_config"] or None)  # ConfigError: exit 2
        try:
            if p["initial_policy"]:
                self.bank = PolicyBank.load(p["initial_policy"], self.config, seed=p["seed"])
            else:
                self.bank = PolicyBank(self.config, seed=p["seed"])
                if p["offline_data"]:
                    self.bank.pretrain(SampleSet.load(p["offline_data"]))
        except (OSError, ValueError) as error:
            raise StartupError(f"policies: {error}") from None
        self._answered: dict[int, array] = {}
        self.malformed = 0
        self._pub_action = publisher(self, c.PICE_ACTION)
        self._pub_policy = publisher(self, c.PICE_POLICY)
        subscription(self, c.PICE_REQUEST, self._on_request)
        self.create_service(c.msg_type(c.RETRAIN_SERVICE[1]), c.RETRAIN_SERVICE[0], self._on_retrain)
        self._action = multiarray(c.ACTION_DIMS, leading=1)
        self._policy = multiarray(c.POLICY_DIMS, leading=1)
        self._publish_policy()

    def _on_request(self, msg) -> None:
        data = np.asarray(msg.data, dtype=float)
        n = (data.size - 10) // _WIDTH
        if data.size < 10 or data.size != 10 + n * _WIDTH or not np.isfinite(data[:10]).all():
            self.malformed += 1
            self.get_logger().error(f"malformed {c.PICE_REQUEST.name}: {data.size} values "
                                    f"({self.malformed} so far)")
            return
        index, reset, x = int(data[0]), bool(data[1]), data[2:10].reshape(4, 2)
        if index not in self._answered:
            version = self.bank.version
            for row in data[10:].reshape(n, _WIDTH):
                phase = int(row[0])
                sample = Sample(phase, row[1:3].copy(), row[3:6].copy(), float(row[6]), row[7:9].copy())
                self.bank.record(phase, sample, reset=reset)
            u = np.array([self.bank.act(phase, x[phase]) for phase in range(4)])
            self._answered[index] = array("d", [float(index), *u.ravel()])
            if self.bank.version != version:
                self._publish_policy()
        self._action.data = self._answered[index]
        self._pub_action.publish(self._action)

    def _on_retrain(self, request, response):
        path = self.params["offline_data"]
        if not path:
            response.success, response.message = False, "no offline_data configured"
            return response
        try:
            results = self.bank.pretrain(SampleSet.load(path))
        except (OSError, ValueError) as error:
            response.success, response.message = False, f"{path}: {error}"
            self.get_logger().error(response.message)
            return response
        self._publish_policy()
        response.success = True
        response.message = (f"retrained from {path}: iterations per phase "
                            f"{[r.iterations for r in results]}, version {self.bank.version}")
        self.get_logger().info(response.message)
        return response

    def _publish_policy(self) -> None:
        self._policy.data = array("d", [float(self.bank.version), *self.bank.snapshot().ravel()])
        self._pub_policy.publish(self._policy)

    def close(self) -> None:
        if self.params["save_path"]:
            self.bank.save(self.params["save_path"])
            print(f"[{c.POLICY_NODE}] saved policies to {self.params['save_path']}", file=sys.stderr)


def main(args: list[str] | None = None) -> int:
    return run_node(c.POLICY_NODE, PolicyServerNode, args)


if __name__ == "__main__":
    sys.exit(main())
