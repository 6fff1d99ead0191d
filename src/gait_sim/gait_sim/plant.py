"""The plant: a person walking with a powered knee prosthesis, in pybullet.

>>> plant = Plant(load_subject("AB1"), load_task("treadmill"), seed=1)
>>> sample = plant.reset()
>>> sample = plant.step(knee_torque=10.0)   # one 1 ms step; returns the sensor sample
>>> plant.truth.stance                      # ground truth, for evaluation only

No ROS import: ``gait_sim.node`` wraps this class for the ROS graph.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet
from kneesim_core.sample import GroundTruth, SensorSample
from pybullet_utils.bullet_client import BulletClient

from gait_sim.human import PULL_OFF_NM_PER_KG, HumanModel
from gait_sim.model import (
    FALL_HEIGHT_FRACTION,
    JOINTS,
    SOLE_DAMPING_NS_PER_M,
    SOLE_STIFFNESS_N_PER_M,
    TRUNK_JOINT,
    build_urdf,
)
from gait_sim.person import ReactiveGains, ReactivePerson
from gait_sim.reflex import ReflexGains, ReflexPerson
from gait_sim.subject import Anthropometry, Subject, Task, anthropometry

DEFAULT_DT_S = 0.001
# Iterations of Bullet's contact solver per step. It has converged by then: at 20 and at 50
# (the former setting) every shipped subject's median peaks, durations, loading peaks and
# stance fractions agree to 0.1 deg, 0.002 of a cycle, 0.01 BW and 0.001, with either
# controller, on both tasks; at 10 to 0.003 of a cycle, at 5 not (0.008)
# (benchmarks/solver_iterations.py). Bullet's step took 28 us against 37 us at 50 on the
# development machine (benchmarks/plant_rtf.py --solver-iterations N prints it).
SOLVER_ITERATIONS = 20
CONTACT_ON_N, CONTACT_OFF_N = 30.0, 10.0  # hysteresis of ground-truth stance [N]
_NOISE_BLOCK = 4096  # steps of noise drawn at once
# Columns of a step's draws. Column 0 is drawn and unused: four draws a step keep the noise
# stream, and so every seed's trace, as it was before a step took its draws as one row.
_ANGLE_NOISE, _LOAD_NOISE, _SPEED_NOISE = 1, 2, 3
START_S, START_KNEE_DEG = 0.72, 55.0  # initial gait fraction and prosthetic knee angle (near the swing peak)
# The person fits the stride (gait_sim.human) to the hip height it walks at, and soles that give
# under load lower it. Fitted to rigid ground, the swinging foot came down early: the prosthetic
# heel struck at 95-96 % of the gait clock and the prosthetic stance lasted 69-70 % of the
# treadmill stride against 66.5 %. Calibrated on the FSM's default walk (benchmarks/load_peak.py
# prints the stance fractions): 0, 1.5, 3, 7.5 and 15 mm gave AB1 treadmill stances of 0.699,
# 0.692, 0.678, 0.624 and 0.599, level ground 0.622 to 0.603 (expected 0.630).
SOLE_SINK_M = 0.003
# The prosthetic foot's ground is dropped for swing once it carries less than this fraction
# of body weight inside the swing window: the person lifts the unloading foot (in place of
# the hip hiking a planar model cannot do) rather than waiting for it to come off by itself.
# The sagittal model has no lateral weight shift, so at the task's toe-off the trailing foot
# still carries 0.5-0.6 BW at 0.6 m/s and 0.7-1.0 BW at 1.0 m/s (measured with the FSM's
# default impedance). At 0.4 BW it waited: the prosthetic toe-off came at 74 % of the cycle
# against 66.5 % on the treadmill, and at 67 % against 63 % on level ground. At 1 BW the foot
# leaves on cue (66-67 % and 62 %); a foot that carries the whole body stays down.
LIFT_OFF_FRACTION = 1.0
LAST_CALL_FOR_GROUND = 0.97  # gait fraction: a swing foot's ground returns by then, see below
PERSONS = ("scripted", "reactive", "reflex")
# The reactive person starts at the prosthetic heel strike (the FSM starts in STF; the
# prototype of gait-models.md section 8 too walked only when it started in prosthetic
# stance), the sound leg in pre-swing. Started in prosthetic mid-stance, the FSM's STF
# never saw a flexion peak and held the knee stiff through pre-swing, the toe pressed
# into the ground.
# The reflex person starts there too: at its literature gains, started at 0.1-0.95 of the
# stride (ten starts), it fell sooner than from 0.02 in 29 of 30 walks (AB1 on level ground
# and treadmill, TF1 on level ground); at 0.95 AB1 on level ground walked 2.4 s against 2.2 s.
REACTIVE_START_S = 0.02
FALL_LEAN_RAD = math.radians(45.0)  # a free trunk leaning further than this counts as a fall


_I = {name: i for i, name in enumerate(JOINTS)}
_SLIDE_X, _SLIDE_Z = _I["slide_x"], _I["slide_z"]
_HIP_S, _KNEE_S, _ANKLE_S = _I["hip_sound"], _I["knee_sound"], _I["ankle_sound"]
_HIP_P, _KNEE_P, _ANKLE_P = _I["hip_prosthetic"], _I["knee_prosthetic"], _I["ankle_prosthetic"]
_TRUNK = len(JOINTS)  # the free-trunk model's ninth joint (gait_sim.model.TRUNK_JOINT)


@dataclass(frozen=True, slots=True)
class PdGains:
    """Human joint PD gains: stiffness per body mass [Nm/rad/kg] and Kd / Kp [s] per joint.

    The PD torque is explicit (computed before the physics step), so Kd * dt must stay
    well below the inertia it acts on; the foot's is tiny, hence its short damping time.
    """

    hip: float
    knee: float
    ankle: float
    hip_damping_time: float = 0.08
    knee_damping_time: float = 0.06
    ankle_damping_time: float = 0.01


class Plant:
    """Planar human-prosthesis walking model stepped at a fixed rate.

    Parameters
    ----------
    subject, task : Subject, Task
        Who walks, and how (treadmill belt speed or self-paced level ground).
    seed : int
        Seeds the stride variability, speed drift and sensor noise; the same seed
        gives the same trace, bit for bit.
    dt : float
        Physics and sensor period [s] (1 kHz by default).
    solver_iterations : int
        Iterations of Bullet's contact solver per step (see :data:`SOLVER_ITERATIONS`).
    person : str
        ``"scripted"`` (the default): the person of :mod:`gait_sim.human` tracks a
        reference stride on a gait clock, each foot on its own ground plane that is
        lowered in swing, the trunk held upright. ``"reactive"``: the person of
        :mod:`gait_sim.person` reacts to its own state and contacts; both feet meet one
        ground plane that is never moved or re-filtered, and the trunk pitches freely.
        ``"reflex"``: the muscle-reflex person of :mod:`gait_sim.reflex` (Geyer and Herr
        2010) on the same body, ground, free trunk and handrail as the reactive one.
    reactive_gains : ReactiveGains, optional
        The reactive person's parameters (its defaults otherwise).
    reflex_gains : ReflexGains, optional
        The reflex person's parameters (its defaults otherwise).
    """

    def __init__(self, subject: Subject, task: Task, seed: int = 0, dt: float = DEFAULT_DT_S,
                 solver_iterations: int = SOLVER_ITERATIONS, person: str = "scripted",
                 reactive_gains: ReactiveGains | None = None, reflex_gains: ReflexGains | None = None):
        self.subject, self.task, self.seed, self.dt = subject, task, seed, dt
        if dt <= 0.0 or solver_iterations < 1:
            raise ValueError(f"dt must be > 0 s and solver_iterations >= 1, got {dt} s and {solver_iterations}")
        if person not in PERSONS:
            raise ValueError(f"person must be one of {', '.join(PERSONS)}, got {person!r}")
        self.person = person
        # Both physics-driven persons (reactive, reflex) share one ground, the free trunk and
        # the handrail; ``reactive`` says so for the rest of the project (kneesim.sim.walk picks
        # the published-range impedance by it).
        self.reactive = person != "scripted"
        self.reflex = person == "reflex"
        self.reactive_gains = reactive_gains or ReactiveGains()
        self.reflex_gains = reflex_gains or ReflexGains()
        self.solver_iterations = solver_iterations
        self.anthro = anthropometry(subject)
        mass = subject.body.mass_kg
        gains = PdGains(hip=subject.gait.hip_stiffness_nm_per_rad_per_kg, knee=8.0, ankle=10.0)
        self._kp = (gains.hip * mass, gains.hip * mass, gains.knee * mass, gains.ankle * mass)
        self._kd = (self._kp[0] * gains.hip_damping_time, self._kp[1] * gains.hip_damping_time,
                    self._kp[2] * gains.knee_damping_time, self._kp[3] * gains.ankle_damping_time)
        pros = subject.prosthesis
        self.torque_limit = pros.torque_limit_nm
        self._fall_height = FALL_HEIGHT_FRACTION * self.anthro.leg_length
        self._pull_off_gain = PULL_OFF_NM_PER_KG * mass
        self._lift_off_n = LIFT_OFF_FRACTION * mass * 9.81
        sensors = pros.sensors
        self._angle_noise_rad = math.radians(sensors.angle_noise_deg)
        self._angle_resolution_rad = math.radians(sensors.angle_resolution_deg)
        self._load_noise_n = sensors.load_noise_n
        # First-order low-pass filters of the velocity estimate and of the load cell.
        self._velocity_alpha = 1.0 - math.exp(-2.0 * math.pi * sensors.velocity_cutoff_hz * dt)
        self._load_beta = 1.0 - math.exp(-2.0 * math.pi * sensors.load_cutoff_hz * dt)

        self._p = BulletClient(connection_mode=pybullet.DIRECT)
        # The calls of every step, bound once: BulletClient looks an attribute up and wraps it
        # anew on each access, which cost ~7 % of a step.
        p = self._p
        self._step_simulation, self._set_motors = p.stepSimulation, p.setJointMotorControlArray
        self._get_joint_states, self._get_contact_points = p.getJointStates, p.getContactPoints
        self._get_aabb, self._reset_base = p.getAABB, p.resetBasePositionAndOrientation
        self._build()
        self.rejected_commands = 0
        self.reset()

    # -- construction ---------------------------------------------------------------------

    def _build(self) -> None:
        p = self._p
        p.resetSimulation()
        p.setGravity(0, 0, -9.81)
        p.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSolverIterations=self.solver_iterations,
                                    deterministicOverlappingPairs=1)
        # One ground plane per foot, at the same height, so that a foot's swing clearance
        # (below) can lower its own plane without touching the other foot's contact.
        # (Toggling collision filters instead flushes the whole body's contact cache and
        # drops the stance foot's contact for a step.)
        # A plane is a static rigid body (maximal coordinates), not a fixed-base multibody:
        # the same contacts, bit for bit, and Bullet's step is ~3.5 us (11 %) shorter.
        # The reactive person's feet share one plane, never moved or re-filtered.
        plane = p.createCollisionShape(pybullet.GEOM_PLANE)
        grounds = [p.createMultiBody(0, plane, useMaximalCoordinates=True)
                   for _ in range(1 if self.reactive else 2)]
        for ground in grounds:
            p.changeDynamics(ground, -1, lateralFriction=1.0, restitution=0.0)
        self.grounds = tuple(grounds)

        urdf = build_urdf(self.anthro, math.radians(self.subject.prosthesis.flexion_stop_deg),
                          free_trunk=self.reactive)
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "human_prosthesis.urdf"
            path.write_text(urdf)
            self._body = p.loadURDF(str(path), useFixedBase=True,
                                    flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        names = [p.getJointInfo(self._body, j)[1].decode() for j in range(p.getNumJoints(self._body))]
        assert tuple(names) == JOINTS + ((TRUNK_JOINT,) if self.reactive else ()), names
        self._joints = list(range(len(names)))
        self._sound_foot, self._prosthetic_foot = _I["ankle_sound"], _I["ankle_prosthetic"]
        self._ground = {self._prosthetic_foot: grounds[0], self._sound_foot: grounds[-1]}
        for foot in (self._sound_foot, self._prosthetic_foot):
            # A compliant sole (shoe / foot shell) rather than rigid contact: smoother
            # ground reaction forces and no contact chatter at 1 kHz.
            p.changeDynamics(self._body, foot, lateralFriction=1.0, restitution=0.0,
                             contactStiffness=SOLE_STIFFNESS_N_PER_M,
                             contactDamping=SOLE_DAMPING_NS_PER_M)
        # The two feet never touch in the sagittal plane (they are side by side).
        p.setCollisionFilterPair(self._body, self._body, self._sound_foot, self._prosthetic_foot, 0)
        if not self.reactive:
            p.setCollisionFilterPair(self._body, grounds[1], self._prosthetic_foot, -1, 0)
            p.setCollisionFilterPair(self._body, grounds[0], self._sound_foot, -1, 0)
        # Switch off the default velocity motors so that joints are torque driven.
        p.setJointMotorControlArray(self._body, self._joints, pybullet.VELOCITY_CONTROL,
                                    forces=[0.0] * len(self._joints))

    # -- public API -----------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> SensorSample:
        """Put the person in mid-stance on the sound leg, the prosthetic knee at its swing peak.

        Starting from the swing peak, not from an extended knee in late swing, lets any
        swing impedance extend the knee for the first landing: a swing-flexion impedance
        stiff enough to shape the swing would otherwise flex a late-swing knee before it
        lands (the first heel strike then came on a 26 deg flexed knee and bounced).
        """
        if seed is not None:
            self.seed = seed
        self._rng = np.random.default_rng(self.seed)
        self._noise_rng = np.random.default_rng([self.seed, 1])
        self._noise_index = _NOISE_BLOCK
        self.human = HumanModel(self.subject, self.anthro, self._rng, sole_sink_m=SOLE_SINK_M)
        self.t = 0.0
        self.steps = 0
        self.speed = self.task.speed_m_s
        self._progress_x = 0.0
        self._tether_force = 0.0
        a = self.anthro
        if self.reactive:
            # The reference stride's pose only starts the walk; from then on the person reacts.
            self.human.reset(s=REACTIVE_START_S, speed=self.speed)
            prosthetic, sound = self.human.drive()
            q0 = {
                "hip_sound": sound.hip, "knee_sound": sound.knee, "ankle_sound": sound.ankle,
                "hip_prosthetic": prosthetic.hip, "knee_prosthetic": max(prosthetic.knee, 0.0),
                "ankle_prosthetic": prosthetic.ankle,
            }
            qd0 = {"hip_sound": sound.hip_rate, "knee_sound": sound.knee_rate,
                   "ankle_sound": sound.ankle_rate, "hip_prosthetic": prosthetic.hip_rate}
            # Start in double support: the lower sole on the ground, neither in it.
            height = max(_leg_height(a, q0["hip_prosthetic"], q0["knee_prosthetic"], q0["ankle_prosthetic"],
                                     a.residual_thigh.length, a.pylon.length),
                         _leg_height(a, q0["hip_sound"], q0["knee_sound"], q0["ankle_sound"],
                                     a.sound_thigh.length, a.sound_shank.length))
            gains = self.reactive_gains
            lean = gains.lean_target
            if self.reflex:
                lean = self.reflex_gains.lean_ref
                limb = self.subject.residual_limb.length_fraction
                self._person = ReflexPerson(self.subject.body.mass_kg, limb, self.reflex_gains, self.dt)
                self._person.reset(ReflexPerson.geyer_angles(lean, (q0["hip_sound"], q0["hip_prosthetic"]),
                                                             q0["knee_sound"], q0["ankle_sound"]))
            else:
                self._person = ReactivePerson(self.subject.body.mass_kg,
                                              self.subject.residual_limb.length_fraction, a.sound_thigh.length,
                                              a.sound_shank.length, a.pylon.length, self.task.speed_m_s, gains)
            self._p.resetJointState(self._body, _TRUNK, lean, 0.0)
        else:
            self.human.reset(s=START_S, speed=self.speed)
            prosthetic, sound = self.human.drive()
            q0 = {
                "hip_sound": sound.hip, "knee_sound": sound.knee, "ankle_sound": sound.ankle,
                "hip_prosthetic": prosthetic.hip,
                "knee_prosthetic": math.radians(START_KNEE_DEG), "ankle_prosthetic": 0.0,
            }
            qd0 = {"hip_sound": sound.hip_rate, "knee_sound": sound.knee_rate,
                   "ankle_sound": sound.ankle_rate, "hip_prosthetic": prosthetic.hip_rate}
            # Start with the sound foot's sole on the ground.
            height = _leg_height(a, q0["hip_sound"], q0["knee_sound"], q0["ankle_sound"],
                                 a.sound_thigh.length, a.sound_shank.length)
        for name, value in q0.items():
            self._p.resetJointState(self._body, _I[name], value, qd0.get(name, 0.0))
        self._p.resetJointState(self._body, _I["slide_z"], height + 0.002, 0.0)
        self._p.resetJointState(self._body, _I["slide_x"], 0.0, self.speed)

        self._torque = 0.0
        self._pylon_axial = 0.0
        self._load_filtered = 0.0
        self._clearing = [False, False]
        if not self.reactive:
            for foot in (self._prosthetic_foot, self._sound_foot):
                self._p.resetBasePositionAndOrientation(self._ground[foot], (0, 0, 0), (0, 0, 0, 1))
        self._stance = False
        self._sound_stance = True
        self._fallen = False
        self._fall_reason: str | None = None
        self._velocity_estimate = 0.0
        self._last_measured_angle = None
        self._read_state()
        _, grf, sound_grf = self._ground_forces()
        self._last_grf = [grf, sound_grf]
        self._truth = self._make_truth(False, False, grf)
        return self._make_sample(self._next_noise())

    def step(self, knee_torque: float) -> SensorSample:
        """Apply ``knee_torque`` [Nm, flexion positive] for one period and return the sensors.

        A NaN or infinite command is rejected (zero torque for this step, counted in
        :attr:`rejected_commands`); a finite one is saturated at the motor's limit.
        """
        if not math.isfinite(knee_torque):
            self.rejected_commands += 1
            knee_torque = 0.0
        limit = self.torque_limit
        self._torque = min(max(knee_torque, -limit), limit)

        noise = self._next_noise()
        self._advance_speed(noise)
        if self.reactive:
            self._apply_reactive_torques()
        else:
            self.human.advance(self.dt, self.speed)
            self._update_swing_clearance()
            self._apply_torques()
        self._step_simulation()
        self.steps += 1
        self.t = self.steps * self.dt
        self._read_state()
        self._update_truth()
        return self._make_sample(noise)

    @property
    def truth(self) -> GroundTruth:
        """Ground truth of the last step (evaluation only)."""
        return self._truth

    @property
    def fall_reason(self) -> str | None:
        """Why the person fell, with the measured value (the first step that counted), or None."""
        return self._fall_reason

    @property
    def tether_force(self) -> float:
        """Forward force of the harness (scripted) or the handrail (reactive) on the pelvis [N]."""
        return self._tether_force

    @property
    def body_weight(self) -> float:
        """Body weight [N]."""
        return self.subject.body.mass_kg * 9.81

    def foot_bottom_height(self) -> float:
        """Height of the prosthetic foot's lowest point above the floor [m] (for toe clearance)."""
        return self._get_aabb(self._body, self._prosthetic_foot)[0][2]

    def close(self) -> None:
        self._p.disconnect()

    # -- internals ------------------------------------------------------------------------

    def _advance_speed(self, noise: list[float]) -> None:
        task = self.task
        if task.speed_drift_sd_m_s > 0.0:
            # Ornstein-Uhlenbeck drift of the self-selected speed around its mean.
            theta = self.dt / task.speed_drift_time_constant_s
            sigma = task.speed_drift_sd_m_s * math.sqrt(2.0 * theta)
            self.speed += theta * (task.speed_m_s - self.speed) + sigma * noise[_SPEED_NOISE]
        self._progress_x += self.speed * self.dt

    def _update_swing_clearance(self) -> None:
        """Lower a foot's ground plane out of reach in swing, once the foot has left it.

        A sagittal model cannot circumduct or hike the hip, which is how people clear
        the ground with a short-flexing leg; without those the swing toe would scuff
        or drag (and a dragged toe vaults the body over it).
        The window closes before heel strike, so landing (and therefore the prosthetic
        knee's extension at heel strike) is simulated in full.
        """
        for k, (foot, s) in enumerate(((self._prosthetic_foot, self.human.s),
                                       (self._sound_foot, (self.human.s + 0.5) % 1.0))):
            in_window = self.human.in_swing_clearance_window(s)
            # The person lifts the sound foot on cue; the prosthetic foot must unload first.
            lifted = k == 1 or self._last_grf[k] < self._lift_off_n
            if in_window and not self._clearing[k] and lifted:
                self._reset_base(self._ground[foot], (0, 0, -1.0), (0, 0, 0, 1))
                self._clearing[k] = True
            elif not in_window and self._clearing[k]:
                # The ground comes back once the foot is above it. A foot still below floor
                # level late in the cycle (a sunken pelvis) gets its ground just under it and
                # lands a little low this once, instead of falling through the world.
                bottom = self._get_aabb(self._body, foot)[0][2]
                if bottom > 0.0 or s > LAST_CALL_FOR_GROUND:
                    self._reset_base(self._ground[foot], (0, 0, min(0.0, bottom)), (0, 0, 0, 1))
                    self._clearing[k] = False

    def _apply_torques(self) -> None:
        q, qd = self._q, self._qd
        prosthetic, sound = self.human.drive()
        kp, kd = self._kp, self._kd
        task = self.task
        forces = [0.0] * len(JOINTS)
        self._tether_force = forces[_SLIDE_X] = (
            task.harness_stiffness_n_per_m * (self._progress_x - q[_SLIDE_X])
            + task.harness_damping_ns_per_m * (self.speed - qd[_SLIDE_X]))
        # The person's pre-swing (gait_sim.human): the prosthetic-side hip servo gives way to a
        # pull-off torque, and the trailing sound knee and ankle relax.
        forces[_HIP_P] = (self._pull_off_gain * prosthetic.pull_off + prosthetic.hip_pre_swing_gain
                          * (kp[0] * (prosthetic.hip - q[_HIP_P])
                             + kd[0] * (prosthetic.hip_rate - qd[_HIP_P])))
        forces[_HIP_S] = kp[1] * (sound.hip - q[_HIP_S]) + kd[1] * (sound.hip_rate - qd[_HIP_S])
        relax = sound.pre_swing_gain
        forces[_KNEE_S] = relax * (kp[2] * (sound.knee - q[_KNEE_S])
                                   + kd[2] * (sound.knee_rate - qd[_KNEE_S]))
        forces[_ANKLE_S] = math.sqrt(relax) * (kp[3] * (sound.ankle - q[_ANKLE_S])
                                               + kd[3] * (sound.ankle_rate - qd[_ANKLE_S]))
        pros = self.subject.prosthesis
        knee_rate = qd[_KNEE_P]
        friction = (pros.knee_coulomb_friction_nm * math.tanh(knee_rate / 0.05)
                    + pros.knee_viscous_friction_nms_per_rad * knee_rate)
        forces[_KNEE_P] = self._torque - friction
        forces[_ANKLE_P] = (-pros.ankle_stiffness_nm_per_rad * q[_ANKLE_P]
                            - pros.ankle_damping_nms_per_rad * qd[_ANKLE_P])
        self._set_motors(self._body, self._joints, pybullet.TORQUE_CONTROL, forces=forces)

    def _apply_reactive_torques(self) -> None:
        q, qd = self._q, self._qd
        person = self._person
        if self.reflex:
            hip_s, hip_p, knee_s, ankle_s = person.torques(
                q[_TRUNK], qd[_TRUNK], (q[_HIP_S], q[_HIP_P]), q[_KNEE_S], qd[_KNEE_S], q[_ANKLE_S],
                self._last_grf[1], self._last_grf[0])
        else:
            person.update_contacts(self.dt, self._last_grf[1], self._last_grf[0])
            hip_s, hip_p, knee_s, ankle_s = person.torques(
                q[_SLIDE_X], qd[_SLIDE_X], q[_TRUNK], qd[_TRUNK], (q[_HIP_S], q[_HIP_P]),
                (qd[_HIP_S], qd[_HIP_P]), (q[_KNEE_S], q[_KNEE_P]), q[_ANKLE_S], qd[_ANKLE_S], qd[_KNEE_S],
                qd[_KNEE_P])
        task = self.task
        self._tether_force = (task.handrail_stiffness_n_per_m * (self._progress_x - q[_SLIDE_X])
                             + task.handrail_damping_ns_per_m * (self.speed - qd[_SLIDE_X]))
        pros = self.subject.prosthesis
        knee_rate = qd[_KNEE_P]
        friction = (pros.knee_coulomb_friction_nm * math.tanh(knee_rate / 0.05)
                    + pros.knee_viscous_friction_nms_per_rad * knee_rate)
        forces = [
            self._tether_force, 0.0, hip_s, knee_s, ankle_s, hip_p, self._torque - friction,
            -pros.ankle_stiffness_nm_per_rad * q[_ANKLE_P] - pros.ankle_damping_nms_per_rad * qd[_ANKLE_P],
            # The hips' reaction on the trunk (gait_sim.model): nothing else acts on it.
            hip_s + hip_p,
        ]
        self._set_motors(self._body, self._joints, pybullet.TORQUE_CONTROL, forces=forces)

    def _read_state(self) -> None:
        self._q, self._qd, _, _ = zip(*self._get_joint_states(self._body, self._joints), strict=False)

    def _ground_forces(self) -> tuple[float, float, float]:
        """Ground reaction forces [N], world frame: the prosthetic foot's fore-aft and
        vertical, the sound foot's vertical."""
        fx = fz_prosthetic = fz_sound = 0.0
        # One query for both feet: only the feet collide, each with its own ground.
        for c in self._get_contact_points(self._body):
            # Normal along the plane's +z; friction directions as reported by Bullet.
            fz = c[9] + c[10] * c[11][2] + c[12] * c[13][2]
            if c[3] == self._prosthetic_foot:
                fz_prosthetic += fz
                fx += c[10] * c[11][0] + c[12] * c[13][0]
            else:
                fz_sound += fz
        return fx, fz_prosthetic, fz_sound

    def _update_truth(self) -> None:
        fx, grf, sound_grf = self._ground_forces()
        self._last_grf = [grf, sound_grf]
        # The load cell in the pylon reads the ground force along the pylon's axis
        # (the foot's own weight and inertia are small against body weight).
        shank = self._q[_HIP_P] - self._q[_KNEE_P]
        self._pylon_axial = grf * math.cos(shank) + fx * math.sin(shank)
        stance = grf > (CONTACT_OFF_N if self._stance else CONTACT_ON_N)
        heel_strike = stance and not self._stance
        toe_off = self._stance and not stance
        self._stance = stance
        self._truth = self._make_truth(heel_strike, toe_off, grf)
        sound_stance = sound_grf > (CONTACT_OFF_N if self._sound_stance else CONTACT_ON_N)
        if not self.reactive:
            if heel_strike:
                self.human.entrain(0.0)
            if sound_stance and not self._sound_stance:
                self.human.entrain(0.5)
        self._sound_stance = sound_stance

    def _make_truth(self, heel_strike: bool, toe_off: bool, grf: float) -> GroundTruth:
        height = self._q[_SLIDE_Z]
        if height < self._fall_height or (self.reactive and abs(self._q[_TRUNK]) > FALL_LEAN_RAD):
            if not self._fallen:
                self._fall_reason = (
                    f"pelvis at {height:.4f} m, below {self._fall_height:.4f} m" if height < self._fall_height
                    else f"trunk leaning {math.degrees(self._q[_TRUNK]):+.1f} deg, beyond "
                         f"{math.degrees(FALL_LEAN_RAD):.0f} deg")
            self._fallen = True
        return GroundTruth(self.t, self._stance, heel_strike, toe_off, self._q[_KNEE_P],
                           self._qd[_KNEE_P], grf, self._last_grf[1], height, self._fallen)

    def _next_noise(self) -> list[float]:
        """This step's standard normal draws, one per noise channel (the _*_NOISE indices)."""
        if self._noise_index >= _NOISE_BLOCK:
            self._noise_block = self._noise_rng.standard_normal((_NOISE_BLOCK, 4)).tolist()
            self._noise_index = 0
        row = self._noise_block[self._noise_index]
        self._noise_index += 1
        return row

    def _make_sample(self, noise: list[float]) -> SensorSample:
        angle = self._q[_KNEE_P] + self._angle_noise_rad * noise[_ANGLE_NOISE]
        resolution = self._angle_resolution_rad
        if resolution > 0:
            angle = round(angle / resolution) * resolution
        # The velocity is the low-passed derivative of the measured angle, as on the device.
        if self._last_measured_angle is not None:
            raw = (angle - self._last_measured_angle) / self.dt
            self._velocity_estimate += self._velocity_alpha * (raw - self._velocity_estimate)
        self._last_measured_angle = angle
        self._load_filtered += self._load_beta * (self._pylon_axial - self._load_filtered)
        load = self._load_filtered + self._load_noise_n * noise[_LOAD_NOISE]
        return SensorSample(self.t, angle, self._velocity_estimate, load, self._torque)


def _leg_height(a: Anthropometry, hip: float, knee: float, ankle: float, thigh: float, shank: float) -> float:
    """Hip height [m] above the lowest point of the leg's sole, from its joint angles [rad]."""
    ankle_z = thigh * math.cos(hip) + shank * math.cos(hip - knee)
    foot = hip - knee + ankle  # sole angle from horizontal, toe up positive
    heel = ankle_z + a.ankle_height * math.cos(foot) + a.heel_offset * math.sin(foot)
    toe = heel - a.foot_length * math.sin(foot)
    return max(heel, toe)
