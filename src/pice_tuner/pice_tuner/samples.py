"""Transition samples (x, u, g, x') of the PICE tuner and their file format.

One sample is one impedance update of one FSM phase: the scaled state x
(peak error / 8 deg, duration error / 0.24 of a gait cycle), the normalised
action u (dK, d theta_e, dC in [-1, 1]) that took effect (a step clipped by
the controller's impedance bounds counts only as far as it went), the
measured stage cost g and the state x' observed after the update (features
averaged over 4 gait cycles).

File format (``.npz``, written by :meth:`SampleSet.save`, loaded without pickle)
-----------------------------------------------------------------------------
========  =========  =======  ==================================================
array     shape      dtype    meaning
========  =========  =======  ==================================================
phase     (N,)       int8     FSM phase 0..3 = STF, STE, SWF, SWE
x         (N, 2)     float64  scaled state [peak error, duration error]
u         (N, 3)     float64  normalised action [dK, d theta_e, dC]
g         (N,)       float64  stage cost of (x, u)
x_next    (N, 2)     float64  scaled state after the update
meta      ()         str      JSON object; keys ``format`` (= "pice-samples/1"),
                              and by convention ``subject``, ``task``,
                              ``scaling`` and ``created_by``
========  =========  =======  ==================================================

Loading refuses a file with a missing array, a wrong shape or dtype kind, a
phase outside 0..3, a non-finite value (unless asked to keep them) or ``meta``
that is not a JSON object, with a ValueError that names the array.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from kneesim_core.phases import N_PHASES
from numpy.typing import ArrayLike, NDArray

STATE_DIM = 2
ACTION_DIM = 3
FORMAT = "pice-samples/1"

_FLOAT_FIELDS = ("x", "u", "g", "x_next")


@dataclass(frozen=True, eq=False)  # array fields: no element-wise __eq__
class Sample:
    """One transition of one phase.

    Attributes
    ----------
    phase : int
        FSM phase index 0..3.
    x : ndarray, shape (2,)
        Scaled state before the update.
    u : ndarray, shape (3,)
        Normalised action applied.
    g : float
        Stage cost of (x, u).
    x_next : ndarray, shape (2,)
        Scaled state after the update.
    """

    phase: int
    x: NDArray[np.float64]
    u: NDArray[np.float64]
    g: float
    x_next: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class SampleSet:
    """A batch of samples as arrays (shapes in the module docstring).

    Construct with keyword arrays, from :class:`Sample` records with
    :meth:`from_samples`, or from a file with :meth:`load`. Shapes and dtypes are
    checked on construction; non-finite values are allowed in memory (live data
    can carry dropouts) and removed by :meth:`filter_valid`.
    """

    phase: NDArray[np.int8]
    x: NDArray[np.float64]
    u: NDArray[np.float64]
    g: NDArray[np.float64]
    x_next: NDArray[np.float64]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        arrays = {
            "phase": np.asarray(self.phase),
            "x": np.asarray(self.x, dtype=float),
            "u": np.asarray(self.u, dtype=float),
            "g": np.asarray(self.g, dtype=float),
            "x_next": np.asarray(self.x_next, dtype=float),
        }
        _check_arrays(arrays)
        arrays["phase"] = arrays["phase"].astype(np.int8)
        for name, value in arrays.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "meta", dict(self.meta))

    def __len__(self) -> int:
        return int(self.g.shape[0])

    @classmethod
    def empty(cls, meta: dict[str, Any] | None = None) -> SampleSet:
        """A set with no samples."""
        return cls(
            phase=np.zeros(0, np.int8),
            x=np.zeros((0, STATE_DIM)),
            u=np.zeros((0, ACTION_DIM)),
            g=np.zeros(0),
            x_next=np.zeros((0, STATE_DIM)),
            meta=meta or {},
        )

    @classmethod
    def from_samples(
        cls, samples: list[Sample], meta: dict[str, Any] | None = None
    ) -> SampleSet:
        """Stack :class:`Sample` records into arrays."""
        if not samples:
            return cls.empty(meta)
        return cls(
            phase=np.array([s.phase for s in samples], dtype=np.int8),
            x=np.array([s.x for s in samples], dtype=float),
            u=np.array([s.u for s in samples], dtype=float),
            g=np.array([s.g for s in samples], dtype=float),
            x_next=np.array([s.x_next for s in samples], dtype=float),
            meta=meta or {},
        )

    def sample(self, i: int) -> Sample:
        """The i-th sample as a record."""
        return Sample(int(self.phase[i]), self.x[i], self.u[i], float(self.g[i]), self.x_next[i])

    def select(self, mask: ArrayLike) -> SampleSet:
        """Samples where the boolean ``mask`` (shape (N,)) or index array selects."""
        return SampleSet(
            self.phase[mask], self.x[mask], self.u[mask], self.g[mask], self.x_next[mask],
            self.meta,
        )

    def for_phase(self, phase: int) -> SampleSet:
        """Samples of one FSM phase."""
        return self.select(self.phase == phase)

    def concatenate(self, other: SampleSet) -> SampleSet:
        """This set followed by ``other`` (keeps this set's meta)."""
        return SampleSet(
            np.concatenate([self.phase, other.phase]),
            np.concatenate([self.x, other.x]),
            np.concatenate([self.u, other.u]),
            np.concatenate([self.g, other.g]),
            np.concatenate([self.x_next, other.x_next]),
            self.meta,
        )

    def finite_mask(self) -> NDArray[np.bool_]:
        """Shape (N,): True where every value of the sample is finite."""
        return (
            np.isfinite(self.x).all(axis=1)
            & np.isfinite(self.u).all(axis=1)
            & np.isfinite(self.g)
            & np.isfinite(self.x_next).all(axis=1)
        )

    def filter_valid(self) -> tuple[SampleSet, int]:
        """Drop samples with any non-finite value.

        Returns
        -------
        clean : SampleSet
            The finite samples, in their original order.
        n_dropped : int
            How many samples were removed.
        """
        mask = self.finite_mask()
        n_dropped = int(mask.size - np.count_nonzero(mask))
        return (self if n_dropped == 0 else self.select(mask)), n_dropped

    def save(self, path: str | os.PathLike[str], *, allow_nonfinite: bool = False) -> None:
        """Write the set as ``.npz`` (format in the module docstring).

        ``numpy.savez`` appends ``.npz`` to a path without that suffix.

        Raises
        ------
        ValueError
            If a value is non-finite and ``allow_nonfinite`` is False, naming the
            array, so that no file is written that a default :meth:`load` refuses.
        """
        if not allow_nonfinite:
            _check_finite({name: getattr(self, name) for name in _FLOAT_FIELDS})
        meta = {"format": FORMAT, **self.meta}
        np.savez(
            path, phase=self.phase, x=self.x, u=self.u, g=self.g, x_next=self.x_next,
            meta=np.array(json.dumps(meta)),
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str], *, allow_nonfinite: bool = False) -> SampleSet:
        """Read a ``.npz`` written by :meth:`save` and validate it.

        Parameters
        ----------
        path : path-like
            File to read.
        allow_nonfinite : bool
            Keep samples with NaN/inf (then call :meth:`filter_valid`); by default
            they make the file invalid.

        Raises
        ------
        ValueError
            Naming the offending array: missing, wrong shape or dtype, phase out of
            range, non-finite values, or ``meta`` not a JSON object.
        """
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("phase", *_FLOAT_FIELDS, "meta") if k not in data.files]
            if missing:
                raise ValueError(f"{os.fspath(path)}: missing array(s) {missing}")
            arrays = {k: data[k] for k in ("phase", *_FLOAT_FIELDS)}
            meta_raw = data["meta"]
        if meta_raw.shape != () or meta_raw.dtype.kind != "U":
            raise ValueError(f"array 'meta' must be a 0-d string, got {meta_raw.dtype} "
                             f"of shape {meta_raw.shape}")
        try:
            meta = json.loads(str(meta_raw))
        except json.JSONDecodeError as err:
            raise ValueError(f"array 'meta' is not valid JSON: {err}") from err
        if not isinstance(meta, dict):
            raise ValueError("array 'meta' must hold a JSON object")
        for name in _FLOAT_FIELDS:
            if arrays[name].dtype.kind not in "fiu":
                raise ValueError(f"array '{name}' must be numeric, got {arrays[name].dtype}")
        _check_arrays(arrays)
        if not allow_nonfinite:
            _check_finite({k: arrays[k] for k in _FLOAT_FIELDS})
        return cls(meta=meta, **arrays)


def _check_arrays(arrays: dict[str, NDArray[Any]]) -> None:
    g = arrays["g"]
    if g.ndim != 1:
        raise ValueError(f"array 'g' has shape {g.shape}, expected (N,)")
    n = g.shape[0]
    for name, tail in (("phase", ()), ("x", (STATE_DIM,)), ("u", (ACTION_DIM,)),
                       ("x_next", (STATE_DIM,))):
        if arrays[name].shape != (n, *tail):
            raise ValueError(
                f"array '{name}' has shape {arrays[name].shape}, expected {(n, *tail)}"
                f" (N = {n} from 'g')"
            )
    phase = arrays["phase"]
    if phase.dtype.kind not in "iu":
        raise ValueError(f"array 'phase' must be integer, got {phase.dtype}")
    if phase.size and (phase.min() < 0 or phase.max() >= N_PHASES):
        raise ValueError(f"array 'phase' has values outside 0..{N_PHASES - 1}")


def _check_finite(arrays: dict[str, NDArray[Any]]) -> None:
    for name, value in arrays.items():
        bad = ~np.isfinite(value)
        if bad.any():
            rows = np.flatnonzero(bad.reshape(bad.shape[0], -1).any(axis=1))
            raise ValueError(
                f"array '{name}' has {rows.size} non-finite row(s), first at index {rows[0]}"
            )
