"""Gymnasium environment: a planar transfemoral-amputee model that learns to walk (issue 6).

The seed's OpenSim model (15 Hill-type muscles, 2 actuators, 14 DoF) reduced to the
sagittal plane of the plant's pybullet model (:mod:`drl_agents.body`):

* Degrees of freedom: pelvis x, z and trunk pitch (free), sound hip, knee, ankle,
  residual hip, prosthetic knee and ankle.
* Muscles: flexor/extensor torque generators, one pair at each sound-leg joint and one
  at the residual hip (Table IV reduced to what a planar model needs: iliopsoas /
  gluteus maximus at both hips, hamstrings / vasti at the knee, tibialis anterior /
  soleus-gastrocnemius at the ankle; biarticular and ab/adductor muscles are dropped).
  Excitations u in [0, 1]; activation a follows da/dt = (u - a) / tau with
  tau = :attr:`EnvConfig.activation_tau_s` when u > a and
  :attr:`EnvConfig.deactivation_tau_s` otherwise (Thelen 2003, the thesis's [25]);
  torque = a * peak torque (per body mass).
* Prosthetic knee and ankle actuators: commands in [-1, 1], the same first-order
  dynamics with :attr:`EnvConfig.actuator_tau_s` (the thesis's coordinate actuators),
  torque = a * the motor's limit. The knee keeps the plant's friction, the ankle the
  prosthetic foot's passive spring and damper.
* Action (10,): 8 muscle excitations, then knee and ankle commands.
* Control step 0.005 s (the thesis's), :attr:`EnvConfig.physics_substeps` physics steps each.
* Termination: the pelvis (hip joints) below 0.6 x leg length. The thesis's threshold
  is 0.6 m for its model; scaling it with the subject keeps the same posture meaning
  (the plant's :data:`gait_sim.model.FALL_HEIGHT_FRACTION`). Also a trunk pitched more
  than :data:`TRUNK_FALL_DEG` from upright: the trunk has no collision shape, so
  without this a model could fold over at the hips with the pelvis still high (random
  policies did, hanging the trunk at its pitch stop) where a person would be on the
  ground. Truncation: the time limit of the registered ids (:data:`MAX_EPISODE_S`).
* Observation (42,), Table I adapted (index: content):
  0 pelvis x minus the reference x [m]; 1 pelvis z [m]; 2 trunk pitch [rad];
  3, 4 pelvis x and z rate [m/s]; 5 pitch rate / 10 [rad/s];
  6-11 leg joint angles [rad] (:data:`~drl_agents.body.LEG_JOINTS`);
  12-17 their rates / 10 [rad/s]; 18-21 ground reaction force fore-aft and vertical,
  sound then prosthetic foot [body weights]; 22-31 activations (actuator states);
  32-39 the reference at t + 1 control step: pelvis z, pitch, six joint angles;
  40, 41 sin and cos of the reference gait phase at t + 1 (not in Table I: it tells
  the policy where in the stride the reference is). Rates are divided by 10 so that
  every entry is of order one.
* Reward: :func:`drl_agents.reward.imitation_reward` against
  :class:`drl_agents.reference.ImitationReference` at the state's time.
* Reset: reference-state initialisation (``init="reference"``: the model is put on
  the reference pose and velocities at a random gait phase, Peng et al. 2018) or the
  reference pose at phase 0 (``init="fixed"``); ``reset(options={"phase": s})`` chooses it.

A non-finite action is replaced by zeros for that step and counted in
``info["rejected_actions"]``; a finite one is clipped to the action bounds.
"""

from __future__ import annotations

import math
import tempfile
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import pybullet
from gait_sim.model import FALL_HEIGHT_FRACTION, SOLE_DAMPING_NS_PER_M, SOLE_STIFFNESS_N_PER_M
from gait_sim.subject import anthropometry, load_subject
from kneesim_core.config import StrictModel, load_model, validate_mapping
from pybullet_utils.bullet_client import BulletClient
from pydantic import Field

from drl_agents.body import DRL_JOINTS, LEG_JOINTS, build_drl_urdf
from drl_agents.reference import ImitationReference
from drl_agents.reward import RewardTerms, imitation_reward

CONTROL_DT_S = 0.005
MAX_EPISODE_S = 10.0
OBS_SIZE = 42
# Slices of the observation that evaluations read back (module docstring).
OBS_JOINT_ANGLES = slice(6, 12)
OBS_GROUND_FORCE = slice(18, 22)
VELOCITY_SCALE = 0.1
TRUNK_FALL_DEG = 60.0
_J = {name: i for i, name in enumerate(DRL_JOINTS)}
_LEG = [_J[name] for name in LEG_JOINTS]
# Muscle groups: (name, joint, +1 flexor / -1 extensor, EnvConfig field of its peak torque).
MUSCLES = (
    ("sound_hip_flexor", "hip_sound", 1.0, "hip_flexor"),
    ("sound_hip_extensor", "hip_sound", -1.0, "hip_extensor"),
    ("sound_knee_flexor", "knee_sound", 1.0, "knee_flexor"),
    ("sound_knee_extensor", "knee_sound", -1.0, "knee_extensor"),
    ("sound_ankle_dorsiflexor", "ankle_sound", 1.0, "ankle_dorsiflexor"),
    ("sound_ankle_plantarflexor", "ankle_sound", -1.0, "ankle_plantarflexor"),
    ("residual_hip_flexor", "hip_prosthetic", 1.0, "hip_flexor"),
    ("residual_hip_extensor", "hip_prosthetic", -1.0, "hip_extensor"),
)
ACTUATORS = ("knee_actuator", "ankle_actuator")
ACTUATOR_NAMES = tuple(m[0] for m in MUSCLES) + ACTUATORS
N_MUSCLES = len(MUSCLES)
CONFIG_DIR = resources.files("drl_agents") / "config"


class PeakTorques(StrictModel):
    """Peak muscle-group torques [Nm per kg body mass]: about 1.3-3 x the joint-moment peaks of
    normal walking (Winter 2009: hip and knee about 1, ankle plantarflexion about 1.5 Nm/kg)."""

    hip_flexor: float = Field(default=1.5, gt=0.0, lt=10.0)
    hip_extensor: float = Field(default=2.0, gt=0.0, lt=10.0)
    knee_flexor: float = Field(default=1.2, gt=0.0, lt=10.0)
    knee_extensor: float = Field(default=2.0, gt=0.0, lt=10.0)
    ankle_dorsiflexor: float = Field(default=0.6, gt=0.0, lt=10.0)
    ankle_plantarflexor: float = Field(default=2.0, gt=0.0, lt=10.0)


class EnvConfig(StrictModel):
    """Settings of :class:`TransfemoralWalkEnv` (``config/env.yaml``)."""

    subject: str = Field(default="TF1", min_length=1, description="shipped name or subject YAML")
    init: Literal["reference", "fixed"] = "reference"
    physics_substeps: int = Field(default=5, ge=1, le=50, description="physics steps per 0.005 s")
    activation_tau_s: float = Field(default=0.01, gt=0.0, lt=1.0)
    deactivation_tau_s: float = Field(default=0.04, gt=0.0, lt=1.0)
    actuator_tau_s: float = Field(default=0.01, gt=0.0, lt=1.0)
    peak_torque_nm_per_kg: PeakTorques = PeakTorques()
    residual_hip_strength: float = Field(
        default=0.8, gt=0.0, le=1.0, description="residual-hip muscles' share of the sound side's"
    )
    ankle_torque_limit_nm: float = Field(default=120.0, gt=0.0, le=300.0)
    joint_damping_nms_per_rad_per_kg: float = Field(default=0.02, ge=0.0, lt=1.0)


def load_env_config(path: str | Path | None = None) -> EnvConfig:
    """Load and validate an environment YAML (the packaged ``config/env.yaml`` by default)."""
    return load_model(EnvConfig, Path(path) if path else Path(str(CONFIG_DIR / "env.yaml")))


class TransfemoralWalkEnv(gym.Env):
    """Planar transfemoral model with muscle-like actuators imitating a walking clip.

    Parameters
    ----------
    config : EnvConfig, optional
        Defaults to ``EnvConfig()``; keyword overrides (``init="fixed"``) go through ``**overrides``.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, config: EnvConfig | None = None, **overrides: Any) -> None:
        config = config or EnvConfig()
        if overrides:
            config = validate_mapping(EnvConfig, {**config.model_dump(), **overrides}, "environment overrides")
        self.config = config
        self.subject = load_subject(config.subject)
        self.anthro = anthropometry(self.subject)
        self.reference = ImitationReference(self.anthro)
        mass = self.subject.body.mass_kg
        self.body_weight = mass * 9.81
        self.fall_height = FALL_HEIGHT_FRACTION * self.anthro.leg_length
        self._trunk_fall = math.radians(TRUNK_FALL_DEG)
        self.physics_dt = CONTROL_DT_S / config.physics_substeps

        peak = config.peak_torque_nm_per_kg
        gains = [sign * getattr(peak, field) * mass * (config.residual_hip_strength
                                                       if joint == "hip_prosthetic" else 1.0)
                 for _, joint, sign, field in MUSCLES]
        gains += [self.subject.prosthesis.torque_limit_nm, config.ankle_torque_limit_nm]
        self.torque_gain = np.array(gains)  # torque per unit activation [Nm], signed
        self._actuated = [_J[joint] for _, joint, _, _ in MUSCLES] + [_J["knee_prosthetic"],
                                                                       _J["ankle_prosthetic"]]
        low = np.concatenate([np.zeros(N_MUSCLES), -np.ones(len(ACTUATORS))]).astype(np.float32)
        self.action_space = gym.spaces.Box(low, np.ones_like(low), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_SIZE,), dtype=np.float32)
        self._action_low, self._action_high = low.astype(np.float64), np.ones(low.size)
        # Exact one-physics-step factors of da/dt = (u - a) / tau for piecewise-constant u.
        self._alpha_up = np.full(low.size, 1.0 - math.exp(-self.physics_dt / config.activation_tau_s))
        self._alpha_down = np.full(low.size, 1.0 - math.exp(-self.physics_dt / config.deactivation_tau_s))
        actuator_alpha = 1.0 - math.exp(-self.physics_dt / config.actuator_tau_s)
        self._alpha_up[N_MUSCLES:] = self._alpha_down[N_MUSCLES:] = actuator_alpha
        self._damping = config.joint_damping_nms_per_rad_per_kg * mass
        self._p = BulletClient(connection_mode=pybullet.DIRECT)
        self._build()
        self.rejected_actions = 0
        self.activation = np.zeros(low.size)
        self.t = 0.0
        self.phase0 = 0.0

    # -- construction ---------------------------------------------------------------------

    def _build(self) -> None:
        p = self._p
        p.setGravity(0, 0, -9.81)
        p.setPhysicsEngineParameter(fixedTimeStep=self.physics_dt, numSolverIterations=20,
                                    deterministicOverlappingPairs=1)
        self._ground = p.createMultiBody(0, p.createCollisionShape(pybullet.GEOM_PLANE))
        p.changeDynamics(self._ground, -1, lateralFriction=1.0, restitution=0.0)
        urdf = build_drl_urdf(self.anthro, math.radians(self.subject.prosthesis.flexion_stop_deg))
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "transfemoral_drl.urdf"
            path.write_text(urdf)
            self._body = p.loadURDF(str(path), useFixedBase=True, flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        names = tuple(p.getJointInfo(self._body, j)[1].decode() for j in range(p.getNumJoints(self._body)))
        assert names == DRL_JOINTS, names
        self._joints = list(range(len(DRL_JOINTS)))
        self._feet = (_J["ankle_sound"], _J["ankle_prosthetic"])
        for foot in self._feet:
            p.changeDynamics(self._body, foot, lateralFriction=1.0, restitution=0.0,
                             contactStiffness=SOLE_STIFFNESS_N_PER_M, contactDamping=SOLE_DAMPING_NS_PER_M)
        p.setCollisionFilterPair(self._body, self._body, self._feet[0], self._feet[1], 0)
        p.setJointMotorControlArray(self._body, self._joints, pybullet.VELOCITY_CONTROL,
                                    forces=[0.0] * len(DRL_JOINTS))

    # -- gymnasium API --------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "phase" in options:
            phase = float(options["phase"])
            if not 0.0 <= phase < 1.0:
                raise ValueError(f"options['phase'] must be a gait fraction in [0, 1), got {phase}")
        elif self.config.init == "reference":
            phase = float(self.np_random.uniform(0.0, 1.0))
        else:
            phase = 0.0
        self.phase0, self.t = phase, 0.0
        ref = self.reference.at(0.0, phase)
        p = self._p
        for j, angle, rate in zip(_LEG, ref.angles, ref.velocities, strict=True):
            low, high = p.getJointInfo(self._body, j)[8:10]
            p.resetJointState(self._body, j, min(max(angle, low), high), rate)
        p.resetJointState(self._body, _J["pelvis_pitch"], ref.pitch, ref.pitch_velocity)
        p.resetJointState(self._body, _J["slide_x"], ref.pelvis[0], ref.pelvis_velocity[0])
        # A millimetre of clearance: the compliant soles settle into the ground.
        p.resetJointState(self._body, _J["slide_z"], ref.pelvis[1] + 0.001, ref.pelvis_velocity[1])
        self.activation = np.zeros(self.action_space.shape)
        self.torque = np.zeros(self.action_space.shape)
        self._read_state()
        return self._observation(), self._info(None)

    def step(self, action):
        u = np.asarray(action, dtype=np.float64).reshape(self.action_space.shape)
        if not np.all(np.isfinite(u)):
            self.rejected_actions += 1
            u = np.zeros_like(u)
        u = np.clip(u, self._action_low, self._action_high)
        p, body = self._p, self._body
        prosthesis = self.subject.prosthesis
        knee, ankle = _J["knee_prosthetic"], _J["ankle_prosthetic"]
        usage = np.zeros_like(u)
        for _ in range(self.config.physics_substeps):
            a = self.activation
            a += (u - a) * np.where(u > a, self._alpha_up, self._alpha_down)
            torque = a * self.torque_gain
            usage += np.abs(torque)
            forces = np.zeros(len(DRL_JOINTS))
            np.add.at(forces, self._actuated, torque)
            qd = self._qd
            forces[_LEG] -= self._damping * qd[_LEG]
            forces[knee] -= (prosthesis.knee_coulomb_friction_nm * math.tanh(qd[knee] / 0.05)
                             + prosthesis.knee_viscous_friction_nms_per_rad * qd[knee])
            forces[ankle] -= (prosthesis.ankle_stiffness_nm_per_rad * self._q[ankle]
                              + prosthesis.ankle_damping_nms_per_rad * qd[ankle])
            forces[: 3] = 0.0  # the pelvis is free: no actuator on x, z, pitch
            p.setJointMotorControlArray(body, self._joints, pybullet.TORQUE_CONTROL, forces=forces.tolist())
            p.stepSimulation()
            self._read_state()
        self.torque = usage / self.config.physics_substeps
        self.t += CONTROL_DT_S
        terms = self.reward_terms()
        reason = self.fall_reason()
        return self._observation(), terms.reward, reason is not None, False, self._info(terms, reason)

    def close(self) -> None:
        if self._p is not None:
            self._p.disconnect()
            self._p = None

    def reward_terms(self) -> RewardTerms:
        """The reward of the present state against the reference at the present time."""
        ref = self.reference.at(self.t, self.phase0)
        q, qd = self._q, self._qd
        pelvis = q[[_J["slide_x"], _J["slide_z"]]]
        angles = np.concatenate([[q[_J["pelvis_pitch"]]], q[_LEG]])
        angles_ref = np.concatenate([[ref.pitch], ref.angles])
        return imitation_reward(pelvis, ref.pelvis, angles, angles_ref, qd[_LEG], ref.velocities,
                                q[_LEG], ref.angles)

    def fall_reason(self) -> str | None:
        """Why the present state ends the episode ("pelvis_height", "trunk_pitch", "non_finite"), or None."""
        q = self._q
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(self._qd))):
            return "non_finite"
        if q[_J["slide_z"]] < self.fall_height:
            return "pelvis_height"
        if abs(q[_J["pelvis_pitch"]]) > self._trunk_fall:
            return "trunk_pitch"
        return None

    def set_joint_state(self, name: str, position: float, velocity: float = 0.0) -> None:
        """Put one joint of :data:`~drl_agents.body.DRL_JOINTS` at a position [m or rad] and rate."""
        if name not in _J:
            raise ValueError(f"unknown joint {name!r}; joints: {', '.join(DRL_JOINTS)}")
        self._p.resetJointState(self._body, _J[name], position, velocity)
        self._read_state()

    # -- internals ------------------------------------------------------------------------

    def _read_state(self) -> None:
        states = self._p.getJointStates(self._body, self._joints)
        self._q = np.array([s[0] for s in states])
        self._qd = np.array([s[1] for s in states])

    def _ground_force(self, foot: int) -> tuple[float, float]:
        """Ground reaction force on a foot [N]: fore-aft, vertical (world frame)."""
        fx = fz = 0.0
        for c in self._p.getContactPoints(self._body, self._ground, foot, -1):
            fz += c[9] + c[10] * c[11][2] + c[12] * c[13][2]
            fx += c[10] * c[11][0] + c[12] * c[13][0]
        return fx, fz

    def _observation(self) -> np.ndarray:
        q, qd = self._q, self._qd
        now = self.reference.at(self.t, self.phase0)
        ahead = self.reference.at(self.t + CONTROL_DT_S, self.phase0)
        bw = self.body_weight
        grf = [f / bw for foot in self._feet for f in self._ground_force(foot)]
        obs = np.concatenate([
            [q[0] - now.pelvis[0], q[1], q[2], qd[0], qd[1], VELOCITY_SCALE * qd[2]],
            q[_LEG], VELOCITY_SCALE * qd[_LEG], grf, self.activation,
            [ahead.pelvis[1], ahead.pitch], ahead.angles,
            [math.sin(2 * math.pi * ahead.phase), math.cos(2 * math.pi * ahead.phase)],
        ])
        return obs.astype(np.float32)

    def _info(self, terms: RewardTerms | None, reason: str | None = None) -> dict[str, Any]:
        ref = self.reference.at(self.t, self.phase0)
        q = self._q
        info: dict[str, Any] = {
            "t": self.t, "phase": ref.phase, "pelvis_x": float(q[_J["slide_x"]]),
            "pelvis_height": float(q[_J["slide_z"]]),
            "angle_error_rad": q[_LEG] - ref.angles, "actuator_torque_nm": self.torque.copy(),
            "rejected_actions": self.rejected_actions, "fall_reason": reason,
        }
        if terms is not None:
            info.update(pose_rmse=terms.pose_rmse, angle_rmse=terms.angle_rmse,
                        velocity_rmse=terms.velocity_rmse, bonus=terms.bonus)
        return info
