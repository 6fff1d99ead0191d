"""Sample watchdog and impedance rate limit of the ``fsm_ic`` node (plain Python, no rclpy).

The controller (:mod:`knee_fsm_ic.controller`) guards against missing
*transitions*; this module guards against missing *samples* and against
impedance jumps.

Sample watchdog (:class:`SampleWatchdog`)
    A gap between two sensor samples longer than ``window_s`` trips it. The
    gap is measured on two clocks:

    - the sample stamps (always): a jump of the stamps by more than the window
      means samples were lost on the way;
    - the wall clock (``wall_clock=True``, real-time mode): no sample for
      ``window_s`` of wall time while the plant runs on its own schedule.

    In lockstep mode the plant advances only when it has the command for its
    last sample, so a wall-clock silence means the plant (and the simulated
    knee) is paused, not that the knee runs uncontrolled: there the window
    applies to the stamps only, i.e. to simulated time.

    While tripped the node commands *damping-only* torque,
    ``tau = -C_safe omega`` saturated at the device limit: no stiffness acts
    on a stale or missing angle, the knee is slowed, never driven. The FSM
    keeps receiving the samples that do arrive, so its phase only ever moves
    forward in order. The watchdog recovers on its own after
    ``recover_samples`` consecutive samples, each within the window of the
    one before.

Impedance rate limit (:func:`rate_violation`)
    An update may change each parameter of each phase by at most
    ``max_step = [dK Nm/deg, d theta_e deg, dC Nms/deg]`` relative to the set
    in force. A set that exceeds it is *refused* (with the reason), not
    clipped: a clipped set would be one the tuner never chose, and the
    tuner's bookkeeping (samples, costs) would then describe an impedance
    that never ran. The one exception is a return to the trial's initial
    set, the known-safe set a safety reset restores.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from knee_fsm_ic.impedance import Phase

TRIPPED, RECOVERED = "tripped", "recovered"
PARAM_NAMES = ("K", "theta_e", "C")


@dataclass(frozen=True, slots=True)
class WatchdogEvent:
    """A change of the watchdog's state.

    Attributes
    ----------
    kind : str
        ``"tripped"`` or ``"recovered"``.
    gap_s : float
        The gap that tripped it [s] (for ``"recovered"``: the longest gap of the outage).
    clock : str
        ``"wall"`` or ``"stamp"``: which clock measured the gap.
    stamp_s : float
        Stamp of the last sample before the event [s] (nan before any sample).
    """

    kind: str
    gap_s: float
    clock: str
    stamp_s: float


class SampleWatchdog:
    """Trips when sensor samples stop for longer than ``window_s``; recovers when they return.

    Parameters
    ----------
    window_s : float
        Longest admissible gap between two samples [s], > 0.
    recover_samples : int
        Consecutive samples within the window needed to recover, >= 1.
    wall_clock : bool
        Also measure gaps on the wall clock (real-time mode); see the module notes.
    """

    def __init__(self, window_s: float, recover_samples: int = 20, wall_clock: bool = True) -> None:
        if not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError(f"window_s must be finite and > 0, got {window_s}")
        if recover_samples < 1:
            raise ValueError(f"recover_samples must be >= 1, got {recover_samples}")
        self.window_s = float(window_s)
        self.recover_samples = int(recover_samples)
        self.wall_clock = wall_clock
        self._last_stamp: float | None = None
        self._last_wall: float | None = None
        self._good = 0
        self._outage_gap = 0.0
        self.tripped = False
        self.trips = 0
        self.recoveries = 0
        self.longest_gap_s = 0.0

    def time_left(self, wall_s: float) -> float:
        """Wall time [s] until :meth:`poll` would trip (inf if it cannot)."""
        if not self.wall_clock or self.tripped or self._last_wall is None:
            return math.inf
        return max(0.0, self._last_wall + self.window_s - wall_s)

    def poll(self, wall_s: float) -> WatchdogEvent | None:
        """Check the wall-clock gap since the last sample; an event if that trips the watchdog."""
        if self.time_left(wall_s) > 0.0:
            return None
        return self._trip(wall_s - self._last_wall, "wall")

    def on_sample(self, stamp_s: float, wall_s: float) -> WatchdogEvent | None:
        """Account for a sample stamped ``stamp_s`` [s] arriving at ``wall_s`` [s].

        Returns the event the sample causes (a trip on a stamp or wall gap, or
        the recovery), or None.
        """
        event = None
        if self._last_stamp is not None:
            stamp_gap = stamp_s - self._last_stamp
            wall_gap = wall_s - self._last_wall if self.wall_clock else 0.0
            gap, clock = (stamp_gap, "stamp") if stamp_gap >= wall_gap else (wall_gap, "wall")
            self.longest_gap_s = max(self.longest_gap_s, gap)
            if gap > self.window_s:
                event = self._trip(gap, clock) if not self.tripped else None
                self._good = 0
                self._outage_gap = max(self._outage_gap, gap)
            elif self.tripped:
                self._good += 1
                if self._good >= self.recover_samples:
                    self.tripped = False
                    self.recoveries += 1
                    event = WatchdogEvent(RECOVERED, self._outage_gap, clock, stamp_s)
        self._last_stamp, self._last_wall = stamp_s, wall_s
        return event

    def _trip(self, gap: float, clock: str) -> WatchdogEvent:
        self.tripped = True
        self.trips += 1
        self._good = 0
        self._outage_gap = gap
        stamp = math.nan if self._last_stamp is None else self._last_stamp
        return WatchdogEvent(TRIPPED, gap, clock, stamp)


def damping_torque(knee_velocity: float, damping_nms_per_deg: float, torque_limit_nm: float) -> float:
    """Safe-mode torque ``-C omega`` [Nm], saturated at +-``torque_limit_nm``; 0 for a non-finite velocity.

    Parameters
    ----------
    knee_velocity : float
        Knee flexion velocity [rad/s].
    damping_nms_per_deg : float
        C [Nms/deg], >= 0.
    torque_limit_nm : float
        Device limit [Nm].
    """
    if not math.isfinite(knee_velocity):
        return 0.0
    tau = -damping_nms_per_deg * math.degrees(knee_velocity)
    return min(torque_limit_nm, max(-torque_limit_nm, tau))


def rate_violation(current: np.ndarray, new: np.ndarray, max_step: np.ndarray,
                   exempt: np.ndarray | None = None) -> str | None:
    """Why ``new`` changes the impedance faster than allowed, or None if it does not.

    Parameters
    ----------
    current, new : ndarray, shape (4, 3)
        Impedance in force and the update, rows STF..SWE, columns [K, theta_e, C].
    max_step : ndarray, shape (3,)
        Largest admissible change per update of [K Nm/deg, theta_e deg, C Nms/deg].
    exempt : ndarray, shape (4, 3), optional
        A set always admissible (the trial's initial, known-safe impedance).
    """
    new = np.asarray(new, dtype=float)
    if exempt is not None and np.array_equal(new, np.asarray(exempt, dtype=float)):
        return None
    step = np.abs(new - np.asarray(current, dtype=float))
    over = step > np.asarray(max_step, dtype=float)[None, :]
    if not over.any():
        return None
    phase, param = (int(i) for i in np.argwhere(over)[0])
    return (f"{Phase(phase).name} {PARAM_NAMES[param]} changes by {step[phase, param]:.4g}, "
            f"more than the {max_step[param]:.4g} allowed per update")
