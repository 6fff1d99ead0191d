"""The graph's SROS2 access-control policy, from the contract: each node may use only its topics.

The Docker image's opt-in secure mode (``docker run ... -e KNEESIM_SECURE=1``,
``ros_ws/sros2_keystore.sh``) makes a keystore, one enclave per process and, from the policy
this module writes, each enclave's signed permissions. Who publishes and who subscribes each
topic is the contract's ``route`` (:data:`kneesim_core.contract.TOPICS`; "all" is every other
node, "every node" every node), and the recorder subscribes to every topic it records (all of
them). Every node also has what any rclpy node needs: ``/rosout``, ``/parameter_events`` and its
own parameter services. ``kneesim launch --compose`` runs plant and fsm_ic in one process, which
has one enclave holding both nodes' profiles (:data:`ENCLAVES`).

Natively the pip Fast DDS has no DDS Security; the application-level publisher checks
(``kneesim_core.node_support.SenderGuard``) stand in (README, "Security").

``python -m kneesim.ros_tools.sros2_policy POLICY.xml`` writes the policy;
``--enclaves`` prints the enclave paths, one a line.
"""

from __future__ import annotations

import argparse
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from kneesim_core import contract as c

NODES = (c.PLANT_NODE, c.FSM_NODE, c.UPDATE_NODE, c.POLICY_NODE, c.RECORDER_NODE)
ENCLAVE_ROOT = "/kneesim"
# Each process's enclave and the nodes it runs: one per node, and the composed 1 kHz pair.
ENCLAVES: dict[str, tuple[str, ...]] = {
    **{f"{ENCLAVE_ROOT}/{node}": (node,) for node in NODES},
    f"{ENCLAVE_ROOT}/loop_pair": (c.FSM_NODE, c.PLANT_NODE),
}
# What every rclpy node uses besides the graph's topics (sros2's common node policies).
NODE_TOPICS_PUBLISHED = ("/rosout", "/parameter_events")
NODE_TOPICS_SUBSCRIBED = ("/parameter_events",)
PARAMETER_SERVICES = ("~/describe_parameters", "~/get_parameter_types", "~/get_parameters",
                      "~/get_type_description", "~/list_parameters", "~/set_parameters",
                      "~/set_parameters_atomically")


def _nodes_named(text: str, publishers: set[str]) -> set[str]:
    names: set[str] = set()
    for word in filter(None, (w.strip() for w in text.split(","))):
        if word == "every node":
            names |= set(NODES)
        elif word == "all":
            names |= set(NODES) - publishers
        elif word in NODES:
            names.add(word)
        else:
            raise ValueError(f"route names {word!r}, which is no node of the graph ({', '.join(NODES)})")
    return names


def topic_routes() -> dict[str, tuple[set[str], set[str]]]:
    """``{topic: (publishing nodes, subscribing nodes)}`` of every topic of the contract.

    Raises
    ------
    ValueError
        A route names something that is not a node of the graph.
    """
    routes = {}
    for topic in c.TOPICS:
        left, _, right = topic.route.partition("->")
        publishers = _nodes_named(left, set())
        routes[topic.name] = (publishers, _nodes_named(right, publishers) | {c.RECORDER_NODE})
    return routes


def node_permissions() -> dict[str, dict[str, set[str]]]:
    """Per node: the topics it may ``publish`` and ``subscribe``, and the services it may ``reply``."""
    routes = topic_routes()
    service, _, server, _ = c.RETRAIN_SERVICE
    permissions = {}
    for node in NODES:
        permissions[node] = {
            "publish": {t for t, (pubs, _) in routes.items() if node in pubs} | set(NODE_TOPICS_PUBLISHED),
            "subscribe": {t for t, (_, subs) in routes.items() if node in subs} | set(NODE_TOPICS_SUBSCRIBED),
            "reply": set(PARAMETER_SERVICES) | ({service} if server.strip("-> ") == node else set()),
        }
    return permissions


def policy_xml() -> str:
    """The SROS2 policy (format 0.2.0, ``ros2 security create_permission``) of :data:`ENCLAVES`."""
    permissions = node_permissions()
    policy = ET.Element("policy", version="0.2.0")
    enclaves = ET.SubElement(policy, "enclaves")
    for path, nodes in ENCLAVES.items():
        profiles = ET.SubElement(ET.SubElement(enclaves, "enclave", path=path), "profiles")
        for node in nodes:
            profile = ET.SubElement(profiles, "profile", ns="/", node=node)
            for kind, tag, parent in (("publish", "topic", "topics"), ("subscribe", "topic", "topics"),
                                      ("reply", "service", "services")):
                group = ET.SubElement(profile, parent, {kind: "ALLOW"})
                for name in sorted(permissions[node][kind]):
                    ET.SubElement(group, tag).text = name
    ET.indent(policy)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(policy, encoding="unicode") + "\n"


def enclave_of(nodes: tuple[str, ...]) -> str:
    """The enclave of the process that runs ``nodes``."""
    for path, members in ENCLAVES.items():
        if set(members) == set(nodes):
            return path
    raise KeyError(f"no enclave runs {nodes}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m kneesim.ros_tools.sros2_policy", description=__doc__)
    parser.add_argument("policy", nargs="?", help="write the policy here (default: standard output)")
    parser.add_argument("--enclaves", action="store_true", help="print the enclave paths instead")
    args = parser.parse_args(argv)
    text = "\n".join(ENCLAVES) + "\n" if args.enclaves else policy_xml()
    if args.policy and not args.enclaves:
        Path(args.policy).write_text(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
