"""Online PICE (the seed's Algorithm 2) for one FSM phase: act, record, update per batch.

The learner acts greedily (plus optional exploration noise), and every batch of
``batch_size`` new samples runs the early-stop test, then one policy
evaluation and improvement (:mod:`pice_tuner.solvers`), put in force unless an
optional check on the data's linear model rates it worse than the policy in
force; after a stop, optional re-activation rules resume learning.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pice_tuner.early_stop import EPS_B, EarlyStopDecision, early_stop_test
from pice_tuner.offline import model_cost, train_offline
from pice_tuner.qfunction import matrix_to_weights
from pice_tuner.samples import Sample, SampleSet
from pice_tuner.solvers import (
    EvaluationInfo,
    GreedyPolicy,
    PiceConfig,
    evaluate_policy,
    initial_matrix,
    make_policy,
    stage_cost,
)


@dataclass(frozen=True)
class OnlineConfig:
    """Parameters of online PICE (Algorithm 2) for one phase.

    Attributes
    ----------
    batch_size : int
        N_b, new samples per policy update (15, printed in the seed).
    eps_b : float
        Early-stop threshold on the batch mean stage cost (0.043, pinned by
        arithmetic, see :mod:`pice_tuner.early_stop`).
    confidence : float
        Level of the slope interval of the early-stop test (0.95; lab's code).
    exploration_sd : float
        SD of the Gaussian noise added to the greedy normalised action while
        learning (0, the seed: Algorithm 2 applies u = pi_i(x) itself, relying
        on the gait's own variability; the calibrated preset adds noise, see
        tuner-calibrated.yaml).
    evaluation_data : {"batch", "all"}
        What each update evaluates the policy on: "batch" (default, the seed's
        Algorithm 2) the batch just completed, 15 equations for 15 unknowns;
        "all" the offline set plus every online sample so far (**not in the
        seed**).
    reactivation_threshold : float or None
        After a stop, learning resumes when the mean stage cost of the last
        ``batch_size`` samples exceeds this; None (default) never (the seed
        says only "until policy update is triggered again"; the calibrated
        preset's 4 eps_b is **inferred**).
    target_box : (float, float) or None
        Half-widths of the target set in scaled states, (peak, duration). With
        it, learning also resumes when fewer than ``reactivation_required`` of
        the last ``reactivation_window`` states reached after the stop lie in
        the box (**inferred**, the success rule turned round). None: cost rule only.
    reactivation_window, reactivation_required : int
        That window and count (10 and 8, the seed's success rule).
    update_check : {"none", "model"}
        Whether an update is put in force unconditionally ("none", default, the
        seed's Algorithm 2) or only where the new greedy policy's discounted
        cost on a linear model fitted to the update's evaluation data
        (:func:`pice_tuner.offline.model_cost`, from those data's states) is no
        higher than the policy's in force ("model", **not in the seed**; the
        online counterpart of ``PiceConfig.final_check``: exact policy
        improvement never raises the cost, so a new policy the data's own model
        rates worse is an artefact of the sampled evaluation). A refused update
        keeps H and its policy; the next batch evaluates that policy again, on
        more data where ``evaluation_data="all"`` (``refused_update="keep"``).
    refused_update : {"keep", "retrain"}
        What a refused update leaves in force: the policy in force ("keep",
        default), or ("retrain", **not in the seed**) the result of offline PICE
        (:func:`pice_tuner.offline.train_offline`, this learner's solver) on the
        same evaluation data from H, where that model rates it no worse than
        the policy in force (it is put in force as an "update" event; H is kept
        where it is not). Kept, the next batch evaluates the same policy again,
        on data that grow by a batch, and its improvement is refused again: on
        benchmarks/pice_lqr.py's systems 0-119 (no early stop, 9 updates each) 33
        of the 120 end in five or more refusals in a row, 11 of them refusing all
        eight after the first update.
    """

    batch_size: int = 15
    eps_b: float = EPS_B
    confidence: float = 0.95
    exploration_sd: float = 0.0
    evaluation_data: Literal["batch", "all"] = "batch"
    reactivation_threshold: float | None = None
    target_box: tuple[float, float] | None = None
    reactivation_window: int = 10
    reactivation_required: int = 8
    update_check: Literal["none", "model"] = "none"
    refused_update: Literal["keep", "retrain"] = "keep"

    def __post_init__(self) -> None:
        if self.batch_size < 3:
            raise ValueError("batch_size must be >= 3 for the slope test")
        if not 0.0 < self.confidence < 1.0 or self.exploration_sd < 0.0:
            raise ValueError("confidence must lie in (0, 1) and exploration_sd be >= 0")
        if not 0 < self.reactivation_required <= self.reactivation_window:
            raise ValueError("reactivation_required must lie in [1, reactivation_window]")
        if self.evaluation_data not in ("batch", "all"):
            raise ValueError(f"unknown evaluation data {self.evaluation_data!r}")
        if self.update_check not in ("none", "model"):
            raise ValueError(f"unknown update check {self.update_check!r}")
        if self.refused_update not in ("keep", "retrain"):
            raise ValueError(f"unknown refused update rule {self.refused_update!r}")
        if self.reactivation_threshold is not None and self.reactivation_threshold <= 0.0:
            raise ValueError("reactivation_threshold must be positive or None")
        if self.target_box is not None and min(self.target_box) <= 0.0:
            raise ValueError("target_box half-widths must be positive")


@dataclass(frozen=True)
class OnlineEvent:
    """One entry of :attr:`OnlinePice.events`.

    Attributes
    ----------
    kind : {"update", "refused", "stop", "reactivate"}
        A policy update, an evaluation the update check did not put in force
        (``OnlineConfig.update_check``), an early stop, or a re-activation of learning.
    n_online : int
        Online samples recorded when it happened.
    decision : EarlyStopDecision or None
        The early-stop test of the batch (None for "reactivate").
    info : EvaluationInfo or None
        The policy evaluation (only for "update" and "refused").
    distance : float
        ||r_new - r_old|| of an update (of the refused candidate for "refused"),
        NaN otherwise.
    wall_time : float
        Time spent deciding and updating [s].
    """

    kind: Literal["update", "refused", "stop", "reactivate"]
    n_online: int
    decision: EarlyStopDecision | None
    info: EvaluationInfo | None
    distance: float
    wall_time: float


class OnlinePice:
    """Online PICE (Algorithm 2) for one FSM phase.

    Use: ``u = learner.act(x)``, apply it, measure x' after the update's gait
    cycles, then ``learner.record(x, u, x_next, reset=...)``.

    Behaviour policy: while learning, the greedy action of the current policy
    plus N(0, exploration_sd^2) noise per normalised component, clipped to the
    box (seeded ``numpy`` Generator); once stopped, the greedy action itself.

    Every ``batch_size`` new samples while learning:

    1. the early-stop test (:func:`~pice_tuner.early_stop.early_stop_test`) runs
       on the batch's stage costs, which the current policy produced; the slope
       condition is skipped if a sample of the batch was recorded with
       ``reset=True``. If it fires, learning stops and the phase keeps the
       current policy (the one the evidence is about, so the test comes before,
       not after, the update of the pseudocode);
    2. otherwise, the current policy is evaluated on the batch (Algorithm 2,
       ``evaluation_data="batch"``) or on all data so far (the offline set
       plus every online sample, ``"all"``) and improved once; with
       ``update_check="model"`` the improved policy replaces the current one
       only if a linear model fitted to those data rates it no worse (with
       ``refused_update="retrain"``, a refused one is replaced by offline PICE
       on the same data, under the same check).

    Re-activation (inferred rules, off by default): while stopped, after each
    new sample, learning resumes with a fresh batch if the last ``batch_size`` samples
    recorded since the stop have a mean stage cost above
    ``reactivation_threshold``, or (with ``target_box``) if fewer than
    ``reactivation_required`` of the last ``reactivation_window`` next states
    since the stop lie in the target set. The second rule exists because the
    cost test alone misses a phase parked just outside the target set: a
    duration error of 3.5 % of the cycle costs 0.011, a quarter of eps_b, so
    the first batch stops and the policy that parked it there is kept. The
    first batch after a re-activation always ends in a policy update: the
    evidence that resumed learning is evidence against the kept policy, and
    re-testing it on a cheap batch would stop again at once.

    Parameters
    ----------
    config : PiceConfig
    online : OnlineConfig
    phase : int
        FSM phase index stored with the samples.
    initial_H : array_like, shape (n, n), optional
        Starting Q matrix (e.g. an offline result); default identity.
    offline : SampleSet, optional
        Offline samples of this phase, used in every evaluation.
    seed : int
        Seed of the exploration noise.
    """

    def __init__(
        self,
        config: PiceConfig | None = None,
        online: OnlineConfig | None = None,
        *,
        phase: int = 0,
        initial_H: ArrayLike | None = None,
        offline: SampleSet | None = None,
        seed: int = 0,
    ) -> None:
        self.config = config or PiceConfig()
        self.online = online or OnlineConfig()
        self.phase = phase
        self.offline = offline
        self.H = initial_matrix(initial_H, self.config)  # current Q matrix, (n, n)
        self.learning = True
        self.events: list[OnlineEvent] = []
        self._policy = make_policy(self.H, self.config)
        self._rng = np.random.default_rng(seed)
        self._records: list[Sample] = []
        self._resets: list[bool] = []
        self._batch_start = 0
        self._must_update = False  # the first batch after a re-activation updates
        self._R_s, self._R_a = self.config.cost_matrices()

    @property
    def policy(self) -> GreedyPolicy:
        """Current target (greedy) policy."""
        return self._policy

    @property
    def samples(self) -> SampleSet:
        """The online samples recorded so far."""
        return SampleSet.from_samples(self._records)

    def act(self, x: ArrayLike) -> NDArray[np.float64]:
        """Behaviour action for state ``x`` (shape (n_x,)) -> shape (n_u,)."""
        u = self._policy(x)
        if self.learning and self.online.exploration_sd > 0.0:
            u = u + self._rng.normal(0.0, self.online.exploration_sd, size=u.shape)
        return np.clip(u, self.config.action_low, self.config.action_high)

    def record(
        self,
        x: ArrayLike,
        u: ArrayLike,
        x_next: ArrayLike,
        g: float | None = None,
        reset: bool = False,
    ) -> OnlineEvent | None:
        """Store one transition and run the batch logic when a batch completes.

        Parameters
        ----------
        x, x_next : array_like, shape (n_x,)
            Scaled states before and after the update (may be non-finite; such
            samples are logged but never reach A and b).
        u : array_like, shape (n_u,)
            Action that was applied.
        g : float, optional
            Measured stage cost; default g(x, u) from the config's R_s, R_a.
        reset : bool
            Whether the safety bound forced an impedance reset at this update.

        Returns
        -------
        OnlineEvent or None
            The event this sample triggered, if any (also appended to ``events``).
        """
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        x_next = np.asarray(x_next, dtype=float)
        if g is None:
            g = float(stage_cost(x, u, self._R_s, self._R_a))
        self._records.append(Sample(self.phase, x, u, float(g), x_next))
        self._resets.append(bool(reset))
        if self.learning:
            n_new = len(self._records) - self._batch_start
            event = self._end_of_batch() if n_new >= self.online.batch_size else None
        else:
            event = self._check_reactivation()
        if event is not None:
            self.events.append(event)
        return event

    def _window_costs(self) -> NDArray[np.float64]:
        return np.array([s.g for s in self._records[-self.online.batch_size:]])

    def _end_of_batch(self) -> OnlineEvent:
        t0 = time.perf_counter()
        decision = early_stop_test(
            self._window_costs(),
            eps_b=self.online.eps_b,
            confidence=self.online.confidence,
            reset_in_window=any(self._resets[self._batch_start:]),
        )
        self._batch_start = len(self._records)
        if decision.stop and not self._must_update:
            self.learning = False
            return OnlineEvent("stop", len(self._records), decision, None, float("nan"),
                               time.perf_counter() - t0)
        if self.online.evaluation_data == "batch":
            data = SampleSet.from_samples(self._records[-self.online.batch_size:])
        else:
            data = self.samples
            if self.offline is not None:
                data = self.offline.concatenate(data)
        r_old = matrix_to_weights(self.H)
        H, info = evaluate_policy(data, self._policy, self.config, warm_start=r_old)
        policy = make_policy(H, self.config)
        distance = float(np.linalg.norm(matrix_to_weights(H) - r_old))
        self._must_update = False
        if self.online.update_check == "model":
            clean, _ = data.filter_valid()
            in_force = model_cost(self._policy, clean, self.config)
            if model_cost(policy, clean, self.config) > in_force:
                retrained = (self._retrained(clean, in_force)
                             if self.online.refused_update == "retrain" else None)
                if retrained is None:
                    return OnlineEvent("refused", len(self._records), decision, info, distance,
                                       time.perf_counter() - t0)
                H, policy = retrained
                distance = float(np.linalg.norm(matrix_to_weights(H) - r_old))
        self.H, self._policy = H, policy
        return OnlineEvent("update", len(self._records), decision, info, distance,
                           time.perf_counter() - t0)

    def _retrained(
        self, data: SampleSet, in_force: float,
    ) -> tuple[NDArray[np.float64], GreedyPolicy] | None:
        """Offline PICE on ``data`` from the policy in force; its result where it is cheaper, else None.

        ``refused_update="retrain"``: :func:`pice_tuner.offline.train_offline`
        with this learner's solver, started from H; its result is returned only
        where ``data``'s linear model rates it no worse than the policy in force
        (``in_force``, that model's cost) and it is not H itself.
        """
        result = train_offline(data, initial_H=self.H, config=self.config)
        if result.returned_iterate == 0 or model_cost(result.policy, data, self.config) > in_force:
            return None
        return result.H, result.policy

    def _check_reactivation(self) -> OnlineEvent | None:
        since_stop = self._records[self._batch_start:]
        costs = np.array([s.g for s in since_stop[-self.online.batch_size:]])
        costs = costs[np.isfinite(costs)]
        threshold = self.online.reactivation_threshold
        costly = (threshold is not None and len(since_stop) >= self.online.batch_size
                  and costs.size > 0 and costs.mean() > threshold)
        if not (costly or self._off_target(since_stop)):
            return None
        self.learning = True
        self._must_update = True
        self._batch_start = len(self._records)
        return OnlineEvent("reactivate", len(self._records), None, None, float("nan"), 0.0)

    def _off_target(self, since_stop: list[Sample]) -> bool:
        """Whether too few of the last states since the stop lie in the target set."""
        box, window = self.online.target_box, self.online.reactivation_window
        if box is None or len(since_stop) < window:
            return False
        # A non-finite state (a lost feature) counts as outside.
        inside = sum(bool(np.all(np.abs(s.x_next) <= box)) for s in since_stop[-window:])
        return inside < self.online.reactivation_required
