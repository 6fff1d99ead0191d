"""``kneesim-loop-pair``: the 1 kHz pair, plant and fsm_ic, as two nodes in one process.

``kneesim launch --compose`` (and graph.launch.py's ``compose:=true``) starts
this in place of ``kneesim-plant`` and ``kneesim-fsm-ic``. The nodes stay the
graph's two nodes, with their own names, parameters (node-specific on the
command line: ``--ros-args -p plant:mode:=lockstep -p fsm_ic:mode:=lockstep``)
and topics, so every other node, the recorder and an outside subscriber see
the same graph. They share one executor, and the plant's loop takes fsm_ic's
sensor samples in the same wait as it waits for the commands
(``PlantNode.drive``): a sample's round trip needs no second process to be
scheduled, and DDS delivers between the two inside the process.

Garbage collection is each node's ``gc`` parameter (``freeze`` by default, see
``kneesim_core.node_support.GC_MODES``); the plant's, the driver's, holds for the process
(``-p plant:gc:=default`` for Python's own).
"""

from __future__ import annotations

import sys

from gait_sim.plant_node import PlantNode
from knee_fsm_ic.fsm_node import FsmNode
from kneesim_core.node_support import run_nodes

from kneesim_core import contract as c


def main(args: list[str] | None = None) -> int:
    return run_nodes(f"{c.PLANT_NODE}+{c.FSM_NODE}", [FsmNode, PlantNode], sys.argv if args is None else args)


if __name__ == "__main__":
    sys.exit(main())
