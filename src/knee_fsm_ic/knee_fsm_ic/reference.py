"""References for validating the FSM controller and the plant.

- :class:`GroundTruthPhaseController` applies the same impedance law and the
  same impedance handling as the FSM controller, but takes the phase from the
  simulator's ground truth. Comparing the two separates detector errors from
  plant or impedance problems.
- :func:`synthetic_gait` builds a sensor stream from Winter's normative knee
  curve and a synthetic pylon load, with known gait events and optional
  sensor noise, for testing detectors without a plant.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from kneesim_core.sample import GroundTruth, SensorSample

from knee_fsm_ic.controller import ImpedanceControllerBase
from knee_fsm_ic.detectors import VelocityEstimator
from knee_fsm_ic.features import normative_knee_curve
from knee_fsm_ic.impedance import DEFAULT_TORQUE_LIMIT_NM, ImpedanceBounds, ImpedanceSet, Phase
from knee_fsm_ic.settings import ControllerConfig

PEAK_HYSTERESIS_DEG = 0.5
FLEXION_ONSET_DEG = 2.0


class GroundTruthPhaseController(ImpedanceControllerBase):
    """Impedance control with the phase taken from ground truth.

    Phase rule: heel strike (or the start of ground contact) enters STF;
    within stance STF lasts until the noise-free knee angle has fallen
    ``PEAK_HYSTERESIS_DEG`` below its in-phase maximum after the knee has
    flexed ``FLEXION_ONSET_DEG`` beyond its in-phase minimum (the stance
    flexion peak), then STE; unloading (see below) or toe-off enters SWF, which
    ends the same way at the swing peak, then SWE. The onset keeps the heel
    strike's impact, which can flex a knee that lands on its extension stop by
    a degree and let it spring back within 20 ms, from being taken for the
    stance peak; the hysteresis does the same for the velocity dips of a
    flexing knee. The first sample starts in STF if the foot
    is in contact, else in SWF. A stance without any flexion goes from STF
    straight to SWF at toe-off: the reference follows the truth, not the FSM's
    order.

    The torque is the impedance law of the phase on the *sensor* angle and
    velocity, exactly as the FSM controller computes it; impedance updates,
    bounds and rejected samples are handled by the shared
    :class:`~knee_fsm_ic.controller.ImpedanceControllerBase`. Its ``step(sample)`` is the
    FSM controller's: the truth comes from ``truth``, asked once per sample, so that one
    closed loop (and :func:`knee_fsm_ic.factory.make_controller`) serves both.

    Parameters
    ----------
    impedance : ImpedanceSet
        Initial impedance, inside ``bounds``.
    bounds : ImpedanceBounds
        Admissible ranges for updates.
    truth : callable
        Returns the simulator's :class:`~kneesim_core.sample.GroundTruth` at the time of the
        sample being stepped (for a plant: ``lambda: plant.truth``).
    torque_limit_nm : float
        Torque saturation [Nm].
    hold_rejected_samples : int
        Rejected samples in a row during which the last torque is held.
    """

    def __init__(
        self,
        impedance: ImpedanceSet,
        bounds: ImpedanceBounds,
        truth: Callable[[], GroundTruth],
        torque_limit_nm: float = DEFAULT_TORQUE_LIMIT_NM,
        hold_rejected_samples: int = 20,
    ) -> None:
        super().__init__(impedance, bounds, torque_limit_nm, hold_rejected_samples)
        self._truth = truth
        self._phase: Phase | None = None
        self._flexed = False  # the knee has flexed FLEXION_ONSET_DEG since the phase began
        self._low = 0.0  # in-phase minimum of the true knee angle [rad]
        self._peak = 0.0  # in-phase maximum of the true knee angle [rad]
        self._carried = False  # the prosthetic foot has carried the body alone this stance

    @classmethod
    def from_config(cls, config: ControllerConfig,
                    truth: Callable[[], GroundTruth]) -> GroundTruthPhaseController:
        """Impedance, bounds, torque limit and sample hold of a controller configuration."""
        return cls(
            config.impedance.to_set(),
            config.impedance_bounds.to_bounds(),
            truth,
            config.torque_limit_nm,
            config.hold_rejected_samples,
        )

    @property
    def phase(self) -> Phase | None:
        """The ground-truth phase; None before the first valid sample."""
        return self._phase

    def step(self, sample: SensorSample) -> float:
        """Advance by one sample and return the knee torque command [Nm].

        Parameters
        ----------
        sample : SensorSample
            What the device measures (used by the impedance law); the phase comes from
            the truth at the same time.
        """
        if not self._accept(sample):
            return self._torque
        self._update_phase(self._truth())
        self._torque = self._holder.torque(self._phase, sample.knee_angle, sample.knee_velocity)
        return self._torque

    def _update_phase(self, truth: GroundTruth) -> None:
        if truth.heel_strike:
            self._carried = False
        elif truth.vertical_grf > 0.0 and truth.sound_vertical_grf == 0.0:
            self._carried = True  # single support on the prosthesis reached
        phase = self._phase
        in_stance_phase = phase is Phase.STF or phase is Phase.STE
        if truth.heel_strike or (truth.stance and phase is None):
            self._enter(Phase.STF)
        elif not truth.stance and (phase is None or in_stance_phase):
            self._enter(Phase.SWF)
        elif phase is Phase.STE and self._carried and (
            truth.sound_vertical_grf > truth.vertical_grf
        ):
            # Unloading: in double support the weight has passed to the sound foot. A
            # powered knee enters swing flexion here, while the toe is still on the
            # ground (pre-swing knee flexion), not at the last contact.
            self._enter(Phase.SWF)
        elif phase is Phase.STF or phase is Phase.SWF:
            self._low = min(self._low, truth.knee_angle)
            self._peak = max(self._peak, truth.knee_angle)
            if truth.knee_angle > self._low + math.radians(FLEXION_ONSET_DEG):
                self._flexed = True
            if self._flexed and truth.knee_angle < self._peak - math.radians(PEAK_HYSTERESIS_DEG):
                self._enter(phase.next())

    def _enter(self, phase: Phase) -> None:
        self._phase = phase
        self._flexed = False
        self._low = math.inf
        self._peak = -math.inf
        if phase is Phase.STF:
            self._apply_pending()


@dataclass(frozen=True)
class SyntheticGait:
    """A synthetic sensor stream with its true gait events.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Sample times [s].
    knee_angle : ndarray, shape (n,)
        Measured knee flexion [rad] (noise and spikes, if any, included).
    knee_velocity : ndarray, shape (n,)
        Measured velocity [rad/s]: the measured angle through the plant's
        first-order low-pass differentiator.
    pylon_load : ndarray, shape (n,)
        Measured pylon load [N], compression positive.
    true_knee_angle : ndarray, shape (n,)
        Noise-free knee flexion [rad].
    heel_strikes : ndarray, shape (m + 1,)
        True heel strikes [s]: the boundaries of the m strides.
    toe_offs, stance_peaks, swing_peaks : ndarray, shape (m,)
        True toe-offs, stance-flexion peaks and swing-flexion peaks [s] (the
        events that end STE, STF and SWF).
    """

    t: np.ndarray
    knee_angle: np.ndarray
    knee_velocity: np.ndarray
    pylon_load: np.ndarray
    true_knee_angle: np.ndarray
    heel_strikes: np.ndarray
    toe_offs: np.ndarray
    stance_peaks: np.ndarray
    swing_peaks: np.ndarray

    def samples(self) -> Iterator[SensorSample]:
        """The stream as :class:`SensorSample` objects (knee torque 0)."""
        for row in zip(
            self.t.tolist(),
            self.knee_angle.tolist(),
            self.knee_velocity.tolist(),
            self.pylon_load.tolist(),
            strict=True,
        ):
            yield SensorSample(*row, 0.0)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def stance_load_profile(s: np.ndarray) -> np.ndarray:
    """Synthetic vertical pylon load over stance, fraction of body weight.

    A double hump after Winter's vertical ground reaction force: peaks of
    1.1 BW at 22 % and 74 % of stance (13 % and 46 % of the gait cycle with
    toe-off at 62 %), a trough of about 0.65 BW between them, a fast rise over
    the first 3 % of stance (heel-strike loading) and a fall over the last 5 %.

    Parameters
    ----------
    s : ndarray
        Fraction of stance, 0 at heel strike, 1 at toe-off.
    """
    s = np.asarray(s, dtype=float)
    humps = 0.65 + 0.45 * (np.exp(-(((s - 0.22) / 0.1) ** 2)) + np.exp(-(((s - 0.74) / 0.1) ** 2)))
    inside = (s >= 0.0) & (s <= 1.0)
    return np.where(inside, humps * _smoothstep(s / 0.03) * _smoothstep((1.0 - s) / 0.05), 0.0)


def synthetic_gait(
    n_strides: int,
    *,
    stride_s: float = 1.2,
    stride_jitter: float = 0.03,
    toe_off_fraction: float = 0.62,
    body_weight_n: float = 700.0,
    sample_rate_hz: float = 1000.0,
    angle_noise_deg: float = 0.0,
    load_noise_bw: float = 0.0,
    spike_fraction: float = 0.0,
    angle_spike_deg: float = 15.0,
    load_spike_bw: float = 0.5,
    velocity_cutoff_hz: float = 25.0,
    seed: int = 0,
) -> SyntheticGait:
    """Synthetic walking: Winter's knee curve and a double-hump pylon load.

    Each stride lasts ``stride_s`` times a factor drawn uniformly from
    ``1 +- stride_jitter``. The knee follows the normative curve over the
    stride; the load follows :func:`stance_load_profile` from heel strike to
    toe-off and is zero in swing.

    Parameters
    ----------
    n_strides : int
        Number of strides m.
    stride_s, stride_jitter : float
        Mean stride time [s] and relative half-range of its variation.
    toe_off_fraction : float
        Toe-off as a fraction of the stride.
    body_weight_n : float
        Body weight [N] (load scale).
    sample_rate_hz : float
        Sampling rate [Hz].
    angle_noise_deg, load_noise_bw : float
        Standard deviation of white Gaussian noise on the angle [deg] and the
        load [fraction of body weight].
    spike_fraction : float
        Fraction of samples with a single-sample spike, drawn independently for
        angle and load, each of random sign.
    angle_spike_deg, load_spike_bw : float
        Spike magnitudes [deg] and [fraction of body weight].
    velocity_cutoff_hz : float
        Cutoff of the velocity channel's low-pass differentiator [Hz].
    seed : int
        Seed of the random generator (stride times, noise, spikes).
    """
    rng = np.random.default_rng(seed)
    strides = stride_s * (1.0 + stride_jitter * rng.uniform(-1.0, 1.0, n_strides))
    heel_strikes = np.r_[0.0, np.cumsum(strides)]
    t = np.arange(0.0, heel_strikes[-1], 1.0 / sample_rate_hz)
    index = np.searchsorted(heel_strikes, t, side="right") - 1
    x = (t - heel_strikes[index]) / strides[index]  # fraction of the stride
    curve = normative_knee_curve()
    true_angle = np.radians(curve(100.0 * x))
    load = body_weight_n * stance_load_profile(x / toe_off_fraction)

    n = t.size
    angle = true_angle + np.radians(angle_noise_deg) * rng.standard_normal(n)
    load = load + load_noise_bw * body_weight_n * rng.standard_normal(n)
    for signal, magnitude in (
        (angle, math.radians(angle_spike_deg)),
        (load, load_spike_bw * body_weight_n),
    ):
        spikes = rng.random(n) < spike_fraction
        signal[spikes] += magnitude * rng.choice((-1.0, 1.0), int(spikes.sum()))

    estimator = VelocityEstimator(velocity_cutoff_hz)
    velocity = np.array(
        [estimator.update(ti, ai) for ti, ai in zip(t.tolist(), angle.tolist(), strict=True)]
    )
    peak_percent, _ = curve.extrema()
    starts = heel_strikes[:-1]
    return SyntheticGait(
        t=t,
        knee_angle=angle,
        knee_velocity=velocity,
        pylon_load=load,
        true_knee_angle=true_angle,
        heel_strikes=heel_strikes,
        toe_offs=starts + toe_off_fraction * strides,
        stance_peaks=starts + peak_percent[Phase.STF] / 100.0 * strides,
        swing_peaks=starts + peak_percent[Phase.SWF] / 100.0 * strides,
    )
