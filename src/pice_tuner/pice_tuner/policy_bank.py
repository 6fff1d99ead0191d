"""The four phases' PICE policies: random or pre-trained start, online learning, files.

:class:`PolicyBank` holds one :class:`~pice_tuner.pice.OnlinePice` learner per
FSM phase (the seed runs the four in parallel, independently). It is what the
policy-server node wraps and what the in-process tuner calls, in the order of
:func:`pice_tuner.update_loop.serve_update`.

Initial policies
----------------
- *random* (``initial=None``): per phase H = M M' / 5 with M a 5 x 5 standard
  normal matrix from ``numpy.random.default_rng([seed, phase])``: PSD, inside
  the ball (||H||_F about 5 << delta = 100), and with an arbitrary feedback
  gain -H_uu^-1 H_ux, like the seed's randomly initialised policies. (The
  identity, the core's default r_initial, is no random policy: its greedy
  action is always 0.)
- *pre-trained*: :meth:`PolicyBank.pretrain` runs offline PICE (Algorithm 1)
  per phase on a sample set; the same samples stay in every later online
  evaluation of that phase.

File format (``.npz``, no pickle; :meth:`PolicyBank.save`, :meth:`PolicyBank.load`)
-----------------------------------------------------------------------------------
=============  ==========  =======  ============================================
array          shape       dtype    meaning
=============  ==========  =======  ============================================
H              (4, 5, 5)   float64  Q-function matrix per phase (STF..SWE) on
                                    z = [x; u], scaled units; PSD, ||H||_F <= delta
version        ()          int64    policy updates since the bank was created
data_phase     (N,)        int8     the training samples (offline set plus the
data_x         (N, 2)      float64  online samples recorded so far), in the
data_u         (N, 3)      float64  ``pice-samples/1`` layout of
data_g         (N,)        float64  :mod:`pice_tuner.samples`
data_x_next    (N, 2)      float64
meta           ()          str      JSON object, ``format`` = "pice-policies/1",
                                    by convention ``seed``, ``source``
                                    ("random", "offline", "online"), ``subject``,
                                    ``task``
=============  ==========  =======  ============================================
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np
from kneesim_core.phases import N_PHASES
from numpy.typing import ArrayLike

from pice_tuner.config import TunerConfig, load_tuner_config
from pice_tuner.pice import OfflineResult, OnlineEvent, OnlinePice, train_offline
from pice_tuner.qfunction import min_eigenvalue
from pice_tuner.samples import Sample, SampleSet

FORMAT = "pice-policies/1"
_DATA_FIELDS = ("phase", "x", "u", "g", "x_next")


def random_policy_matrix(seed: int, phase: int, n: int = 5) -> np.ndarray:
    """A random PSD Q matrix H = M M' / n for ``(seed, phase)``, shape (n, n)."""
    M = np.random.default_rng([seed, phase]).standard_normal((n, n))
    return M @ M.T / n


class PolicyBank:
    """One online PICE learner per FSM phase.

    Parameters
    ----------
    config : TunerConfig
        PICE and online parameters.
    seed : int
        Seeds the random initial policies (if ``initial`` is None) and the
        exploration noise of each phase (``[seed, phase]``).
    initial : array_like, shape (4, 5, 5), optional
        Initial Q matrices; random policies if None.
    data : SampleSet, optional
        Training samples used in every online evaluation (the offline set of a
        pre-trained bank).
    meta : dict, optional
        Kept and written to files (subject, task, source ...).
    """

    def __init__(
        self,
        config: TunerConfig,
        seed: int = 0,
        initial: ArrayLike | None = None,
        data: SampleSet | None = None,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self.config = config
        self.seed = int(seed)
        self.meta = {"source": "random" if initial is None else "given", **(meta or {})}
        if initial is None:
            H = np.stack([random_policy_matrix(self.seed, p) for p in range(N_PHASES)])
        else:
            H = np.array(initial, dtype=float)
            n = config.pice_config().n_x + config.pice_config().n_u
            if H.shape != (N_PHASES, n, n) or not np.isfinite(H).all():
                raise ValueError(f"initial must be a finite (4, {n}, {n}) array, got {H.shape}")
        self.version = 0
        self.events: list[tuple[int, OnlineEvent]] = []  # (phase, event), in order
        self._data = data if data is not None else SampleSet.empty()
        self._learners = self._make_learners(H)

    def _make_learners(self, H: np.ndarray) -> list[OnlinePice]:
        pice, online = self.config.pice_config(), self.config.online_config()
        learners = []
        for p in range(N_PHASES):
            offline = self._data.for_phase(p)
            learners.append(OnlinePice(
                pice, online, phase=p, initial_H=H[p],
                offline=offline if len(offline) else None, seed=[self.seed, p],
            ))
        return learners

    @property
    def learners(self) -> list[OnlinePice]:
        """The four learners (STF, STE, SWF, SWE)."""
        return self._learners

    @property
    def learning(self) -> np.ndarray:
        """Shape (4,) bool: online learning active per phase."""
        return np.array([learner.learning for learner in self._learners])

    def updated_phases(self) -> list[int]:
        """Phases whose policy was updated online, ascending."""
        return sorted({p for p, e in self.events if e.kind == "update"})

    def pretrain(self, samples: SampleSet) -> list[OfflineResult]:
        """Offline PICE (Algorithm 1) per phase; the samples stay as offline data.

        Non-finite samples are dropped (and counted in each result's ``n_dropped``).
        A phase without samples keeps its current policy and is reported with an
        empty result (``iterations == 0``).
        """
        pice = self.config.pice_config()
        clean, _ = samples.filter_valid()
        results = []
        H = self.snapshot()
        for p in range(N_PHASES):
            phase_samples = samples.for_phase(p)
            if len(clean.for_phase(p)) == 0:
                results.append(OfflineResult(H[p], self._learners[p].policy, np.zeros(0),
                                             np.zeros(0), [], False, len(phase_samples), 0))
                continue
            result = train_offline(phase_samples, initial_H=None, config=pice)
            results.append(result)
            H[p] = result.H
        self._data = clean
        self._learners = self._make_learners(H)
        self.meta["source"] = "offline"
        self.version += 1
        return results

    def act(self, phase: int, x: ArrayLike) -> np.ndarray:
        """Behaviour action of ``phase`` at scaled state ``x`` (2,): normalised (3,)."""
        return self._learners[phase].act(x)

    def record(self, phase: int, sample: Sample, reset: bool = False) -> OnlineEvent | None:
        """Feed one transition sample to its phase's learner (online PICE batches).

        Parameters
        ----------
        phase : int
            FSM phase 0..3; must match ``sample.phase``.
        sample : Sample
            (x, u, g, x') of one update.
        reset : bool
            The safety reset happened at the update that completed the sample.

        Returns
        -------
        OnlineEvent or None
            A policy update, early stop or re-activation, if the sample triggered one.
        """
        if sample.phase != phase or not 0 <= phase < N_PHASES:
            raise ValueError(f"sample of phase {sample.phase} recorded as phase {phase}")
        event = self._learners[phase].record(sample.x, sample.u, sample.x_next, g=sample.g,
                                             reset=reset)
        if event is not None:
            self.events.append((phase, event))
            if event.kind == "update":
                self.version += 1
        return event

    def snapshot(self) -> np.ndarray:
        """Current Q matrices, shape (4, 5, 5) (a copy); :attr:`version` counts updates."""
        return np.stack([learner.H for learner in self._learners])

    def training_data(self) -> SampleSet:
        """The offline data plus every online sample recorded (finite or not)."""
        data = self._data
        for learner in self._learners:
            data = data.concatenate(learner.samples)
        return data

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the bank (format in the module docstring). ``.npz`` is appended if missing."""
        data, _ = self.training_data().filter_valid()
        meta = {**self.meta, "format": FORMAT, "seed": self.seed}
        np.savez(
            path, H=self.snapshot(), version=np.int64(self.version),
            meta=np.array(json.dumps(meta)),
            **{f"data_{name}": getattr(data, name) for name in _DATA_FIELDS},
        )

    @classmethod
    def load(
        cls, path: str | os.PathLike[str], config: TunerConfig | None = None, seed: int | None = None
    ) -> PolicyBank:
        """Read a bank written by :meth:`save` and validate it.

        Parameters
        ----------
        path : path-like
        config : TunerConfig, optional
            Default: the packaged configuration.
        seed : int, optional
            Exploration seed of the new bank; default the seed stored in the file.

        Raises
        ------
        ValueError
            Naming the problem: missing array, wrong format tag or shape, H not
            PSD or outside the ball, invalid data.
        """
        config = config or load_tuner_config()
        where = os.fspath(path)
        with np.load(path, allow_pickle=False) as f:
            needed = ["H", "version", "meta", *(f"data_{n}" for n in _DATA_FIELDS)]
            missing = [k for k in needed if k not in f.files]
            if missing:
                raise ValueError(f"{where}: missing array(s) {missing}")
            H = np.array(f["H"], dtype=float)
            version = int(f["version"])
            meta_raw = str(f["meta"])
            arrays = {n: f[f"data_{n}"] for n in _DATA_FIELDS}
        try:
            meta = json.loads(meta_raw)
        except json.JSONDecodeError as err:
            raise ValueError(f"{where}: array 'meta' is not valid JSON: {err}") from err
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise ValueError(f"{where}: not a {FORMAT} file (meta {meta_raw[:80]!r})")
        if H.shape != (N_PHASES, 5, 5) or not np.isfinite(H).all():
            raise ValueError(f"{where}: array 'H' must be a finite (4, 5, 5) array, got {H.shape}")
        delta = config.pice.delta
        for p in range(N_PHASES):
            if min_eigenvalue(H[p]) < -1e-9 or np.linalg.norm(H[p]) > delta * (1 + 1e-9):
                raise ValueError(f"{where}: H[{p}] is not PSD or lies outside the ball {delta:g}")
        try:
            data = SampleSet(**arrays)
        except ValueError as err:
            raise ValueError(f"{where}: data: {err}") from err
        if not data.finite_mask().all():
            raise ValueError(f"{where}: data has non-finite samples")
        stored_seed = int(meta.pop("seed", 0))
        meta.pop("format", None)
        bank = cls(config, stored_seed if seed is None else seed, initial=H, data=data, meta=meta)
        bank.version = version
        return bank
