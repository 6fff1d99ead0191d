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

``--gc freeze`` (before ``--ros-args``): ``gc.freeze()`` once the nodes are
built, so that a full collection in the loop no longer traverses the
start-up's objects (imports, pybullet, scipy): ``benchmarks/loop_profile.py``
timed one such gen-2 collection in an 8 s lockstep run at 214-445 ms, a stall
of hundreds of samples in real time; frozen, the longest pause was 1.4 ms.
``benchmarks/graph_rtf.py --variants`` measures it against the default.
"""

from __future__ import annotations

import argparse
import gc
import sys

from gait_sim.plant_node import PlantNode
from knee_fsm_ic.fsm_node import FsmNode
from kneesim_core.node_support import run_nodes

from kneesim_core import contract as c

GC_MODES = {"default": lambda: None, "freeze": gc.freeze}


def main(args: list[str] | None = None) -> int:
    args = sys.argv if args is None else args
    parser = argparse.ArgumentParser(prog="kneesim-loop-pair", description=__doc__.splitlines()[0])
    parser.add_argument("--gc", default="default", choices=list(GC_MODES),
                        help="freeze: gc.freeze() after start-up")
    split = args.index("--ros-args") if "--ros-args" in args else len(args)
    options = parser.parse_args(args[1:split])
    return run_nodes(f"{c.PLANT_NODE}+{c.FSM_NODE}", [FsmNode, PlantNode], [args[0], *args[split:]],
                     started=GC_MODES[options.gc])


if __name__ == "__main__":
    sys.exit(main())
