"""The gait phases and the per-phase shapes every package derives its counts from.

Adding a phase means adding it here (and its settings in the YAML files, which are
keyed by phase name); no other module spells how many phases there are.
"""

from __future__ import annotations

from enum import IntEnum


class Phase(IntEnum):
    """The FSM phases, in the only order they may occur."""

    STF = 0  # stance flexion
    STE = 1  # stance extension
    SWF = 2  # swing flexion
    SWE = 3  # swing extension

    def next(self) -> Phase:
        return Phase((self + 1) % len(Phase))


# "STF", "STE", "SWF", "SWE": the phases' names in order, for tables, plots and CSV columns.
PHASE_NAMES = tuple(phase.name for phase in Phase)
N_PHASES = len(Phase)
# The impedance parameters of a phase, in the order of every (N_PHASES, N_PARAMS) array:
# stiffness K [Nm/deg], equilibrium angle theta_e [deg], damping C [Nms/deg].
IMPEDANCE_PARAMS = ("K", "theta_e", "C")
N_PARAMS = len(IMPEDANCE_PARAMS)
IMPEDANCE_SHAPE = (N_PHASES, N_PARAMS)
IMPEDANCE_SIZE = N_PHASES * N_PARAMS
# The tuner's state per phase: x = [P - P_d, D - D_d] (peak and duration errors).
STATE_DIM = 2
