"""Dempster-Shafer evidence on the two-hypothesis frame {T, N}.

Each phase transition of the FSM is a binary question: has the gait event
that ends the current phase happened (T, transition) or not (N, no
transition)? A source of evidence (pylon load, knee angle, knee velocity,
time in phase) answers with a mass assignment over the focal sets {T}, {N}
and the whole frame Theta = {T, N}. Mass on Theta is ignorance: the source
does not know, as opposed to splitting its mass evenly between T and N.

Sources are combined with Dempster's rule. The conflict K, the mass that the
unnormalised (conjunctive) combination puts on the empty set, is reported
with every combination rather than silently normalised away: a high K says
that the sources contradict each other, which is worth recording next to a
transition even when the transition fires.

Design of the source mass functions
-----------------------------------
The mass functions of Liu et al. (2014), whose transition rules the PICE seed
uses, are not available here; :func:`ramp_mass` is this project's own design.
A source compares one signal with a threshold. Far on the transition side the
source commits ``max_belief`` to {T}; far on the other side it commits
``max_disbelief`` to {N}; in between, across a band of ``width`` centred on
the threshold, the two masses trade linearly. Whatever is not committed stays
on Theta, so every source keeps an ignorance floor of at least
``1 - max(max_belief, max_disbelief)`` and no single source can ever force
or veto a transition on its own. A source that is only a *precondition* (for
example "the knee is flexed" before the stance-flexion peak) gets a small
``max_belief`` and a large ``max_disbelief``: being flexed is weak evidence
for the event, being extended is strong evidence against it. A one-sided
source sets one of the two to zero.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

_SUM_TOLERANCE = 1e-9
# Below this normalisation factor (1 - K) the sources are treated as totally
# conflicting: dividing by it would turn rounding noise into certainty.
_TOTAL_CONFLICT_MARGIN = 1e-12


@dataclass(frozen=True, slots=True)
class MassAssignment:
    """Basic belief assignment on {T, N}: masses on {T}, {N} and Theta.

    Attributes
    ----------
    transition : float
        m({T}), evidence that the transition has happened.
    no_transition : float
        m({N}), evidence that it has not.
    ignorance : float
        m(Theta), uncommitted mass.

    Raises
    ------
    ValueError
        If a mass is negative or not finite, or the three do not sum to 1.
    """

    transition: float
    no_transition: float
    ignorance: float

    def __post_init__(self) -> None:
        t, n, u = self.transition, self.no_transition, self.ignorance
        # `not x >= 0` is also true for NaN.
        if not (t >= 0.0 and n >= 0.0 and u >= 0.0):
            raise ValueError(f"masses must be non-negative and finite, got ({t}, {n}, {u})")
        if abs(t + n + u - 1.0) > _SUM_TOLERANCE:
            raise ValueError(f"masses must sum to 1, got {t + n + u!r}")

    @classmethod
    def vacuous(cls) -> MassAssignment:
        """Total ignorance: all mass on Theta."""
        return cls(0.0, 0.0, 1.0)

    @property
    def belief(self) -> float:
        """Bel(T) = m({T}): evidence that necessarily supports the transition."""
        return self.transition

    @property
    def plausibility(self) -> float:
        """Pl(T) = m({T}) + m(Theta) = 1 - Bel(N): evidence not against the transition."""
        return self.transition + self.ignorance


@dataclass(frozen=True, slots=True)
class Combination:
    """The result of Dempster's rule.

    Attributes
    ----------
    mass : MassAssignment
        Combined, normalised masses (vacuous when the sources conflict totally).
    conflict : float
        K, the mass the conjunctive combination put on the empty set, in [0, 1].
    total_conflict : bool
        True when K = 1: the sources contradict each other completely, Dempster's
        rule is undefined, and ``mass`` is reported as total ignorance instead.
    """

    mass: MassAssignment
    conflict: float
    total_conflict: bool

    @property
    def belief(self) -> float:
        """Bel(T) of the combined masses."""
        return self.mass.transition

    @property
    def plausibility(self) -> float:
        """Pl(T) of the combined masses."""
        return self.mass.transition + self.mass.ignorance


Masses = tuple[float, float, float]
"""``(m(T), m(N), m(Theta))`` as plain floats: the allocation-free form used per sample."""


def dempster(masses: Iterable[Masses]) -> tuple[float, float, float, float]:
    """Dempster's rule on plain mass triples; see :func:`combine`.

    The triples are trusted (non-negative, summing to 1): this is the per-sample
    path of the detectors, whose sources come from :func:`ramp_masses`.

    Returns
    -------
    tuple of 4 float
        ``(m(T), m(N), m(Theta), K)`` after normalisation; ``(0, 0, 1, 1)`` on
        total conflict.
    """
    t, n, u = 0.0, 0.0, 1.0  # the vacuous assignment is the neutral element
    for t2, n2, u2 in masses:
        # Conjunctive rule: {T} & {T} = {T} & Theta = {T}; likewise for {N};
        # {T} & {N} is empty and its mass (the conflict) is simply not carried.
        t, n, u = t * (t2 + u2) + u * t2, n * (n2 + u2) + u * n2, u * u2
    norm = t + n + u  # = 1 - K
    if norm <= _TOTAL_CONFLICT_MARGIN:
        return 0.0, 0.0, 1.0, 1.0
    t, n = t / norm, n / norm
    return t, n, max(1.0 - t - n, 0.0), min(max(1.0 - norm, 0.0), 1.0)


def combine(masses: Iterable[MassAssignment]) -> Combination:
    """Dempster's rule of combination for any number of independent sources.

    The sources are first combined conjunctively without normalisation; on the
    frame {T, N} the focal sets intersect as {T} & {N} = empty and
    Theta & X = X. The mass left on the empty set is the conflict K, and the
    result is normalised by 1 - K once at the end, which equals combining the
    sources pairwise with normalisation (the rule is associative).

    Parameters
    ----------
    masses : iterable of MassAssignment
        One assignment per source. No source at all gives total ignorance.

    Returns
    -------
    Combination
        Normalised masses, the conflict K and whether it was total.
    """
    t, n, u, conflict = dempster((m.transition, m.no_transition, m.ignorance) for m in masses)
    return Combination(MassAssignment(t, n, u), conflict, conflict >= 1.0)


def ramp_masses(
    value: float,
    threshold: float,
    width: float,
    max_belief: float,
    max_disbelief: float,
    below: bool = False,
) -> Masses:
    """:func:`ramp_mass` as a plain triple, without checking the parameters (per-sample path)."""
    # Written with branches rather than min/max: this runs several times per sample.
    s = 0.5 + ((threshold - value) if below else (value - threshold)) / width
    if s <= 0.0:
        return 0.0, max_disbelief, 1.0 - max_disbelief
    if s >= 1.0:
        return max_belief, 0.0, 1.0 - max_belief
    t = max_belief * s
    n = max_disbelief * (1.0 - s)
    u = 1.0 - t - n  # >= 0 since t + n <= max(max_belief, max_disbelief), up to rounding
    return t, n, u if u > 0.0 else 0.0


def ramp_mass(
    value: float,
    threshold: float,
    width: float,
    max_belief: float,
    max_disbelief: float | None = None,
    *,
    below: bool = False,
) -> MassAssignment:
    """Mass function of one source: a linear ramp across a threshold.

    With ``s = clip(0.5 + (value - threshold) / width, 0, 1)`` (mirrored when
    ``below``), the source assigns ``m(T) = max_belief * s``,
    ``m(N) = max_disbelief * (1 - s)`` and the rest to Theta. At the threshold
    the source is split, half a band beyond it the source is at its maximum.

    Parameters
    ----------
    value : float
        The signal, in the unit of ``threshold`` and ``width``.
    threshold : float
        Centre of the ramp.
    width : float
        Width of the ramp (> 0), same unit.
    max_belief : float
        m(T) far on the transition side, in [0, 1].
    max_disbelief : float, optional
        m(N) far on the other side, in [0, 1]; ``max_belief`` if omitted
        (a symmetric source).
    below : bool
        If True, values *below* the threshold support the transition (e.g.
        unloading: load below a fraction of the stance load).

    Returns
    -------
    MassAssignment
        The source's masses; ignorance is at least ``1 - max(max_belief, max_disbelief)``.
    """
    if max_disbelief is None:
        max_disbelief = max_belief
    if not width > 0.0:
        raise ValueError(f"width must be positive, got {width}")
    if not (0.0 <= max_belief <= 1.0 and 0.0 <= max_disbelief <= 1.0):
        raise ValueError(
            f"max_belief and max_disbelief must lie in [0, 1], got {max_belief}, {max_disbelief}"
        )
    return MassAssignment(*ramp_masses(value, threshold, width, max_belief, max_disbelief, below))
