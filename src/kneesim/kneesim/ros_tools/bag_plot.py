"""``kneesim bag plot BAG --out DIR``: the gait, the features and the tuner's updates of a recorded bag.

Any bag of the graph will do (``kneesim launch``, ``make run``, ``ros2 bag record``):

- ``knee_angle.png``: the knee angle over the gait cycle (mean +- SD over the strides,
  Winter's normative curve, the task's targets, the phase entries as fsm_ic detected them,
  the true toe-off), above the last seconds against time on the detected phases;
- ``features.png``: each stride's features P and D against the targets;
- ``impedance.png``: the impedance in force (K, theta_e, C per phase) at each update.

The per-sample record is ``/knee/fsm/state`` (stamp, knee angle, velocity, pylon load,
torque, phase as fsm_ic saw them), the strides are cut at fsm_ic's heel strikes with the
same feature extraction as the tuner, the truth events come from ``/ground_truth/gait_event``
and the impedance from ``/knee/impedance``. The same figures as ``kneesim walk``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from knee_fsm_ic.features import ReceivedStrides, load_targets
from knee_fsm_ic.impedance import Phase
from kneesim_core.codecs import CodecError, decode_fsm_state, decode_impedance, decode_status
from kneesim_core.config import ConfigError

from kneesim.plots import pyplot, save_figure
from kneesim.ros_tools.bag import BagError, read_messages
from kneesim.sim.walk import WalkLog, plot_features, plot_walk
from kneesim_core import contract as c

PARAMETERS = (("K", "K (Nm/deg)"), ("theta_e", "theta_e (deg)"), ("C", "C (Nms/deg)"))
DECODERS = {c.FSM_STATE.name: decode_fsm_state, c.TRUTH_EVENT.name: decode_status,
            c.IMPEDANCE.name: decode_impedance}  # the topics read, with their codecs


def walk_log_from_bag(bag: str | Path) -> tuple[WalkLog, list[tuple[int, np.ndarray]]]:
    """The bag's per-sample record and strides as a :class:`WalkLog`, and its impedance history.

    Returns
    -------
    log : WalkLog
        ``t`` [s, sim time], ``knee_angle`` [rad], ``pylon_load`` [N], ``torque`` [Nm] and
        ``phase`` per sample from /knee/fsm/state; ``strides`` cut at fsm_ic's heel strikes, less
        those with a gap in the record (:class:`~knee_fsm_ic.features.ReceivedStrides`);
        ``heel_strikes`` / ``toe_offs`` [s] from /ground_truth/gait_event.
    impedance : list of (update index, ndarray of shape (4, 3))
        Each impedance put in force, in order (index -1: the initial one).

    Raises
    ------
    BagError
        If the bag has no /knee/fsm/state samples.
    """
    log = WalkLog(detector="fsm_ic")
    stream = ReceivedStrides()  # a gap (a recorder restarted between bag parts) voids its stride
    impedance: list[tuple[int, np.ndarray]] = []
    for topic, _, msg in read_messages(bag, list(DECODERS)):
        try:  # a message without its topic's layout is left out of the figures
            decoded = DECODERS[topic](msg)
        except CodecError:
            continue
        if topic == c.FSM_STATE.name:
            t = decoded.t
            if log.t and t <= log.t[-1]:
                continue  # a restarted plant starts again at 0: keep the first run
            label = int(decoded.phase)
            log.t.append(t)
            log.knee_angle.append(decoded.knee_angle)
            log.pylon_load.append(decoded.pylon_load)
            log.torque.append(decoded.torque)
            log.phase.append(label)
            stride, _ = stream.update(t, math.degrees(decoded.knee_angle),
                                      Phase(label) if label in Phase._value2member_map_ else None)
            if stride is not None:
                log.strides.append(stride)
        elif topic == c.TRUTH_EVENT.name:
            if decoded.message in ("heel_strike", "toe_off") and "t" in decoded.values:
                (log.heel_strikes if decoded.message == "heel_strike" else log.toe_offs).append(
                    float(decoded.values["t"]))
        else:
            impedance.append((int(decoded.index), decoded.impedance))
    if not log.t:
        raise BagError(f"{bag}: no {c.FSM_STATE.name} samples (recorded without fsm_ic?)")
    return log, impedance


def plot_impedance(impedance: list[tuple[int, np.ndarray]], path: Path, title: str) -> Path:
    """K, theta_e and C of each phase against the update that put them in force."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(12.0, 4.0), sharex=True)
    index = np.array([i for i, _ in impedance])
    values = np.array([v for _, v in impedance]).reshape(-1, 4, 3)
    for column, (ax, (_, label)) in enumerate(zip(axes, PARAMETERS, strict=True)):
        for p in Phase:
            ax.step(index, values[:, p, column], where="post", marker="o", ms=3, label=p.name)
        ax.set_xlabel("Update (-1: initial)")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{title}: impedance in force ({max(len(index) - 1, 0)} updates)")
    return save_figure(fig, path)


def plot_bag(bag: str | Path, out: str | Path, task: str = "treadmill") -> list[Path]:
    """Write the figures of ``bag`` into ``out``; their paths."""
    log, impedance = walk_log_from_bag(bag)
    targets = load_targets(task)
    out, name = Path(out), Path(bag).name
    paths = [plot_walk(log, targets, out / "knee_angle.png", f"{name}: knee angle over the gait cycle"),
             plot_features(log, targets, out / "features.png", f"{name}: per-stride features")]
    if impedance:
        paths.append(plot_impedance(impedance, out / "impedance.png", name))
    return paths


def main_plot(bag: str, out: str | None, task: str) -> int:
    """``kneesim bag plot BAG``: 0 written, 2 unreadable bag or unknown task."""
    try:
        paths = plot_bag(bag, out if out is not None else Path("out/bag_plot") / Path(bag).name, task)
    except (BagError, ConfigError) as error:
        print(f"kneesim bag plot: {error}", file=sys.stderr)
        return 2
    print("plots: " + " ".join(str(p) for p in paths))
    return 0


def plot_command(args: argparse.Namespace) -> int:
    """``kneesim bag plot BAG``: 0 written, 2 unreadable bag or unknown task."""
    return main_plot(args.bag, args.out, args.task)
