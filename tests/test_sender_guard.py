"""SenderGuard's rule for publishers that share the expected node's name (issue 24).

Without DDS Security a rogue node can name itself ``fsm_ic``. The guard decides on
what the graph shows and when each publisher first appeared and last sent; these
tests drive it with a graph and a clock of their own, so each step is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from kneesim_core.node_support import SenderGuard

from kneesim_core import contract as c
from kneesim_core import node_support

A, B, C = (bytes([k]) * 16 for k in (1, 2, 3))


@dataclass
class Endpoint:  # what get_publishers_info_by_topic gives, as far as the guard reads it
    endpoint_gid: bytes
    node_name: str = c.FSM_NODE
    node_namespace: str = "/"


class Graph:
    """A node's view of the graph: the publishers on the guarded topic."""

    def __init__(self) -> None:
        self.publishers: list[Endpoint] = []

    def get_publishers_info_by_topic(self, topic: str) -> list[Endpoint]:
        assert topic == c.TORQUE_COMMAND.name
        return list(self.publishers)


@pytest.fixture
def clock(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(node_support.time, "monotonic", lambda: now[0])
    return now


def _guard(graph: Graph, reports: list[str]) -> SenderGuard:
    return SenderGuard(graph, c.TORQUE_COMMAND, c.FSM_NODE, reports.append)


def test_a_node_of_the_same_name_never_takes_over_a_silent_controller_it_spoke_beside(clock) -> None:
    """The soak's hole: fsm_ic, starved of samples under load, sent nothing for 1.7 s, and a second
    node named fsm_ic that had been on the graph all along took over after 0.5 s of silence."""
    graph, reports = Graph(), []
    graph.publishers = [Endpoint(A), Endpoint(B)]
    guard = _guard(graph, reports)
    guard.check_graph()  # both seen while A is about to speak
    assert guard.accepts(A) is True
    clock[0] += 0.001
    assert guard.accepts(B) is False
    clock[0] += 2.0  # A silent for 2 s, four times HANDOVER_S
    assert guard.accepts(B) is False
    assert guard.accepts(A) is True  # and A, back, is still the one in use
    assert guard.refused == 2
    assert len(reports) == 1 and "another node named fsm_ic" in reports[0] and B.hex() in reports[0]


def test_a_restarted_controller_succeeds_the_dead_one(clock) -> None:
    """A publisher that first appears after the one in use last sent takes over once that one has been
    silent for HANDOVER_S (fsm_ic restarted after a SIGKILL), not before."""
    graph, reports = Graph(), []
    graph.publishers = [Endpoint(A)]
    guard = _guard(graph, reports)
    assert guard.accepts(A) is True
    clock[0] += 0.3
    graph.publishers.append(Endpoint(C))  # the restarted node, beside its dead predecessor's endpoint
    guard.check_graph()
    clock[0] += 0.1
    assert guard.accepts(C) is False  # 0.4 s of silence: too soon
    clock[0] += 1.2
    assert guard.accepts(C) is True
    assert guard.accepts(C) is True
    assert guard.refused == 1 and len(reports) == 1


def test_a_controller_that_was_only_starved_wins_back_from_its_successor(clock) -> None:
    """If the one in use was only silent and speaks again, it takes over again; the node that came up
    during its silence is refused from then on, and reported once."""
    graph, reports = Graph(), []
    graph.publishers = [Endpoint(A)]
    guard = _guard(graph, reports)
    assert guard.accepts(A) is True
    clock[0] += 1.0
    graph.publishers.append(Endpoint(C))  # appears during A's silence: a successor by the rule above
    assert guard.accepts(C) is True
    clock[0] += 0.01
    assert guard.accepts(A) is True
    assert guard.accepts(C) is False
    clock[0] += 5.0  # A silent again: C was seen before A's last message, so it is no successor now
    assert guard.accepts(C) is False
    assert guard.refused == 2
    assert len(reports) == 1 and "in use before, speaks again" in reports[0] and C.hex() in reports[0]


def test_other_nodes_are_refused_whatever_the_timing(clock) -> None:
    graph, reports = Graph(), []
    graph.publishers = [Endpoint(A), Endpoint(B, node_name="bad_input_peer")]
    guard = _guard(graph, reports)
    assert guard.accepts(A) is True
    clock[0] += 10.0
    assert guard.accepts(B) is False and guard.accepts(B) is False
    assert guard.foreign_publishers == 1 and "node /bad_input_peer" in reports[0]
