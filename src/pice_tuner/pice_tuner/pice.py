"""Policy iteration with constraint embedded (PICE) for one FSM phase: the public API.

Li, Wen, Gao, Si, Huang, "Towards expedited impedance tuning of a robotic
prosthesis for personalized gait assistance by reinforcement learning control",
IEEE T-RO 2022 (the seed), Sections III-IV. One learner per FSM phase, with

- state x in R^2: [peak error / 8 deg, duration error / 0.24 gait cycle],
- action u in U = [-1, 1]^3: normalised [dK, d theta_e, dC],
- stage cost g = x' R_s x + u' R_a u (eq. 5),
- Q(x, u) = [x; u]' H [x; u] with H PSD and ||H||_F <= delta (eq. 9, 21).

A policy iteration alternates *policy evaluation* (solve the projected Bellman
equation of the target policy from off-policy samples, eq. 16-22) and *policy
improvement* (the box-constrained QP of eq. 19). The code lives in three
modules, each read top to bottom: :mod:`pice_tuner.solvers` (configuration,
greedy policy, evaluation), :mod:`pice_tuner.offline` (:func:`train_offline`,
Algorithm 1) and :mod:`pice_tuner.online` (:class:`OnlinePice`, Algorithm 2).
"""

from pice_tuner.offline import OfflineResult, estimated_cost, model_cost, train_offline
from pice_tuner.online import OnlineConfig, OnlineEvent, OnlinePice
from pice_tuner.solvers import (
    EvaluationInfo,
    GreedyPolicy,
    LstdSystem,
    PiceConfig,
    build_lstd,
    evaluate_policy,
    initial_matrix,
    make_policy,
    solve_projected_bellman,
    stage_cost,
)

__all__ = [
    "EvaluationInfo",
    "GreedyPolicy",
    "LstdSystem",
    "OfflineResult",
    "OnlineConfig",
    "OnlineEvent",
    "OnlinePice",
    "PiceConfig",
    "build_lstd",
    "estimated_cost",
    "evaluate_policy",
    "initial_matrix",
    "make_policy",
    "model_cost",
    "solve_projected_bellman",
    "stage_cost",
    "train_offline",
]
