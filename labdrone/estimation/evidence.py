"""Dempster–Shafer evidence theory on a frame of up to 16 named hypotheses (thesis §4.5).

A `Frame` (evidence_sets.py) names the hypotheses; a set of hypotheses (a *focal set*) is an
integer bit mask, bit ``i`` standing for ``frame.names[i]`` (``0`` is the empty set,
``frame.omega`` the whole frame Ω).
A `MassFunction` is an immutable dense vector of ``2**n`` masses indexed by mask (eq. 4.5, 4.6):
every mass finite and non-negative, the masses summing to 1 within `MASS_SUM_TOLERANCE`, no mass on
the empty set unless asked for (``allow_empty=True``: the unnormalised conjunctive rule's
"open world" result).

Operations (each returns a new `MassFunction` whose ``conflict`` attribute is the conflict K of
the combination that produced it):

- `conjunctive` — the unnormalised conjunctive rule, m12(A) = Σ_{B∩C=A} m1(B) m2(C), K on ∅;
- `dempster` — eq. 4.9, the conjunctive rule normalised by 1 − K; `TotalConflictError` at K = 1;
- `yager` — eq. 4.10, the conflict K moved to Ω (total mass stays 1);
- `combine` — any of the three over a sequence of sources at once. For Yager's rule this is the
  n-source rule (the joint conjunction, then its ∅ mass to Ω): Yager's rule is not associative,
  and folding it pairwise would depend on the order of the sources;
- `discount` — eq. 4.11, m_α(A) = α m(A), m_α(Ω) = 1 − α + α m(Ω);
- belief (eq. 4.7), plausibility (eq. 4.8), commonality, pignistic probability (methods);
- `decide` — the decision rule of eq. 4.21.

Speed: the conjunctive rule is computed through commonalities, q(A) = Σ_{B⊇A} m(B). Conjunctive
combination multiplies them exactly, q12 = q1 q2, and the Möbius inverse gives m12 back. For frames
of up to `evidence_sets.MATRIX_MAX_HYPOTHESES` hypotheses the two transforms are precomputed
2^n × 2^n matrices (three BLAS matrix-vector products per combination, about 3 µs for 5
hypotheses against about 0.5 ms for pyds' loop over pairs of focal sets,
benchmarks/bench_evidence.py); above, the fast O(n 2^n) butterfly transforms. The inverse subtracts, so a mass that is exactly 0 comes
back as about ±1e-17: the stored vector keeps that noise and every accessor reads masses at or
below `ROUNDING_NOISE` as 0 (cleaning it inside each combination would cost more than the rest).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from .evidence_sets import EvidenceError, Frame, FrameTables, SetSpec, from_commonality, to_commonality

__all__ = [
    "MASS_SUM_TOLERANCE",
    "TOTAL_CONFLICT_TOLERANCE",
    "ROUNDING_NOISE",
    "EvidenceError",
    "TotalConflictError",
    "Frame",
    "MassFunction",
    "SetSpec",
    "conjunctive",
    "dempster",
    "yager",
    "combine",
    "conflict",
    "discount",
    "decide",
]

MASS_SUM_TOLERANCE = 1e-9
"""How far from 1 the masses given to `MassFunction` may sum (eq. 4.6)."""

TOTAL_CONFLICT_TOLERANCE = 1e-12
"""Dempster's rule refuses a conflict K with 1 − K below this (eq. 4.9 divides by 1 − K)."""

ROUNDING_NOISE = 1e-14
"""Masses at or below this read as 0: the Möbius inverse's rounding noise where the exact mass is 0."""

RULES = ("dempster", "yager", "conjunctive")


class TotalConflictError(EvidenceError):
    """Dempster's rule on sources in total conflict (K = 1): eq. 4.9 is undefined."""


# --------------------------------------------------------------------------------------------
# Mass function
# --------------------------------------------------------------------------------------------


class MassFunction:
    """A basic belief assignment m on a `Frame` (thesis eq. 4.5, 4.6); immutable.

    Parameters
    ----------
    frame
        The frame of discernment.
    masses
        Focal set → mass; a set is a mask, a hypothesis name or an iterable of names. Sets not
        given have mass 0. Each mass must be finite and non-negative, and they must sum to 1
        within ``tolerance``.
    allow_empty
        Accept mass on the empty set (an unnormalised, "open world" mass function).
    tolerance
        Allowed distance of the sum of masses from 1.

    Raises
    ------
    EvidenceError
        A mass that is negative or not finite, a set given twice, mass on ∅ without
        ``allow_empty``, or masses not summing to 1; the message names the set by its hypotheses.

    Attributes
    ----------
    conflict : float
        The conflict K of the combination that produced this mass function (for `yager`, the mass
        moved to Ω; for `conjunctive`, the mass on ∅); 0 for one built directly.

    Notes
    -----
    A combination result is stored as the Möbius inverse computed it, rounding noise included
    (about ±1e-17 where the exact mass is 0); every accessor reads masses below
    `ROUNDING_NOISE` as 0. Mass functions compare by identity; use `allclose`.
    """

    __slots__ = ("_frame", "_m", "_conflict", "_clean")

    def __init__(self, frame: Frame, masses: Mapping[SetSpec, float], *, allow_empty: bool = False,
                 tolerance: float = MASS_SUM_TOLERANCE) -> None:
        if not isinstance(frame, Frame):
            raise EvidenceError(f"mass function: expected a Frame; got {type(frame).__name__}")
        m = np.zeros(frame.size)
        seen: set[int] = set()
        for spec, value in masses.items():
            key = frame.mask(spec)
            if key in seen:
                raise EvidenceError(f"mass of {frame.label(key)}: the set is given twice")
            seen.add(key)
            m[key] = _check_mass(frame, key, value)
        _check_sum(frame, m, allow_empty, tolerance)
        for name, value in (("_frame", frame), ("_m", m), ("_conflict", 0.0), ("_clean", None)):
            object.__setattr__(self, name, value)

    @classmethod
    def from_array(cls, frame: Frame, masses: NDArray[np.float64], *, allow_empty: bool = False,
                   tolerance: float = MASS_SUM_TOLERANCE) -> MassFunction:
        """A mass function from a dense vector, shape (2**n,), indexed by focal-set mask (copied)."""
        a = np.array(masses, dtype=np.float64)
        if a.shape != (frame.size,):
            raise EvidenceError(f"mass vector: expected shape ({frame.size},) for a frame of {frame.n} "
                                f"hypotheses; got {a.shape}")
        bad = np.flatnonzero(~np.isfinite(a) | (a < 0.0))
        if bad.size:
            _check_mass(frame, int(bad[0]), float(a[bad[0]]))
        _check_sum(frame, a, allow_empty, tolerance)
        return _wrap(frame, a, 0.0)

    @classmethod
    def vacuous(cls, frame: Frame) -> MassFunction:
        """Total ignorance: m(Ω) = 1."""
        a = np.zeros(frame.size)
        a[frame.omega] = 1.0
        return _wrap(frame, a, 0.0)

    @classmethod
    def simple(cls, frame: Frame, focal: SetSpec, mass: float) -> MassFunction:
        """A simple support function: m(A) = ``mass``, m(Ω) = 1 − ``mass`` (A ≠ ∅)."""
        key = frame.mask(focal)
        if key == 0:
            raise EvidenceError("simple support function: expected a non-empty focal set; got ∅")
        if isinstance(mass, bool) or not isinstance(mass, (int, float)) or not 0.0 <= mass <= 1.0:
            raise EvidenceError(f"mass of {frame.label(key)}: expected a number in [0, 1]; got {mass!r}")
        a = np.zeros(frame.size)
        a[frame.omega] = 1.0 - mass
        a[key] += mass
        return _wrap(frame, a, 0.0)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("MassFunction is immutable")

    def __reduce__(self):
        return (_wrap, (self._frame, np.array(self._m), self._conflict))

    @property
    def frame(self) -> Frame:
        return self._frame

    @property
    def conflict(self) -> float:
        return self._conflict

    @property
    def masses(self) -> NDArray[np.float64]:
        """The dense masses, shape (2**n,), indexed by mask; read-only."""
        return self._read()

    def _read(self) -> NDArray[np.float64]:
        if self._clean is None:
            v = np.where(self._m > ROUNDING_NOISE, self._m, 0.0)
            v.flags.writeable = False
            _set_clean(self, v)
        return self._clean  # type: ignore[return-value]

    def __getitem__(self, spec: SetSpec) -> float:
        """m(A)."""
        return float(self._read()[self._frame.mask(spec)])

    def focal_sets(self) -> tuple[tuple[int, float], ...]:
        """(mask, mass) of every set with positive mass, by mask."""
        m = self._read()
        return tuple((int(i), float(m[i])) for i in np.flatnonzero(m))

    def to_dict(self) -> dict[tuple[str, ...], float]:
        """{hypothesis names: mass} of the focal sets (∅ is the empty tuple)."""
        return {self._frame.names_of(k): v for k, v in self.focal_sets()}

    def __repr__(self) -> str:
        body = ", ".join(f"{self._frame.label(k)}: {v:.6g}" for k, v in self.focal_sets())
        return f"MassFunction({body})"

    def allclose(self, other: MassFunction, *, atol: float) -> bool:
        """Same frame and every mass within ``atol``."""
        return self._frame == other._frame and bool(np.allclose(self._read(), other._read(), rtol=0.0, atol=atol))

    def belief(self, spec: SetSpec) -> float:
        """bel(A) = Σ_{∅≠B⊆A} m(B) (eq. 4.7)."""
        a = self._frame.mask(spec)
        m = self._read()
        return float(m[(self._frame._get_tables().index & ~a) == 0].sum() - m[0])

    def plausibility(self, spec: SetSpec) -> float:
        """pl(A) = Σ_{B∩A≠∅} m(B) (eq. 4.8)."""
        a = self._frame.mask(spec)
        return float(self._read()[(self._frame._get_tables().index & a) != 0].sum())

    def commonality(self, spec: SetSpec) -> float:
        """q(A) = Σ_{B⊇A} m(B); q(∅) is the total mass, 1."""
        a = self._frame.mask(spec)
        return float(self._read()[(self._frame._get_tables().index & a) == a].sum())

    def pignistic(self) -> NDArray[np.float64]:
        """BetP(ω) = Σ_{A∋ω} m(A) / (|A| (1 − m(∅))), shape (n,), in frame order (Smets).

        Raises
        ------
        EvidenceError
            All the mass is on ∅ (nothing to share out).
        """
        t = self._frame._get_tables()
        m = self._read()
        norm = 1.0 - float(m[0])
        if norm <= TOTAL_CONFLICT_TOLERANCE:
            raise EvidenceError("pignistic probability: all the mass is on ∅; expected m(∅) < 1")
        w = np.zeros(t.index.size)
        w[1:] = m[1:] / t.popcount[1:]
        out = np.empty(t.n)
        for i in range(t.n):
            out[i] = w.reshape(-1, 2, 1 << i)[:, 1, :].sum()  # Σ over the sets holding hypothesis i
        return out / norm


_new = object.__new__
_set_frame = MassFunction._frame.__set__  # type: ignore[attr-defined]
_set_m = MassFunction._m.__set__  # type: ignore[attr-defined]
_set_conflict = MassFunction._conflict.__set__  # type: ignore[attr-defined]
_set_clean = MassFunction._clean.__set__  # type: ignore[attr-defined]


def _wrap(frame: Frame, a: NDArray[np.float64], k: float) -> MassFunction:
    """A `MassFunction` around a vector this module computed (valid by construction); no copy.

    The slot setters are called directly: building the result is a sizeable part of a
    combination's cost on a small frame.
    """
    obj = _new(MassFunction)
    _set_frame(obj, frame)
    _set_m(obj, a)
    _set_conflict(obj, k)
    _set_clean(obj, None)
    return obj


def _check_mass(frame: Frame, key: int, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise EvidenceError(f"mass of {frame.label(key)}: expected a number; got {value!r}")
    v = float(value)
    if not math.isfinite(v) or v < 0.0:
        raise EvidenceError(f"mass of {frame.label(key)}: expected a finite non-negative number; got {v!r}")
    return v


def _check_sum(frame: Frame, m: NDArray[np.float64], allow_empty: bool, tolerance: float) -> None:
    if not allow_empty and m[0] != 0.0:
        raise EvidenceError(f"mass of ∅: expected 0 (only an unnormalised combination puts mass on the "
                            f"empty set; pass allow_empty=True); got {float(m[0])!r}")
    total = math.fsum(m.tolist())
    if abs(total - 1.0) > tolerance:
        focal = ", ".join(f"{frame.label(int(k))}: {m[k]:.6g}" for k in np.flatnonzero(m))
        raise EvidenceError(f"masses sum to {total!r}; expected 1 within {tolerance:g} (eq. 4.6); "
                            f"focal sets {focal or '(none)'}")


# --------------------------------------------------------------------------------------------
# Combination
# --------------------------------------------------------------------------------------------


def _same_frame(m1: MassFunction, m2: MassFunction) -> Frame:
    f = m1._frame
    if f is not m2._frame and f != m2._frame:
        raise EvidenceError(f"combination: expected mass functions on one frame; got {f!r} and {m2._frame!r}")
    return f


def _joint_commonality(f: Frame, a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """q12 = q1 q2: the commonality of the conjunctive combination (exact), shape (2**n,)."""
    t = f._tables or f._get_tables()
    q = to_commonality(t, a)
    q *= to_commonality(t, b)
    return q


def conjunctive(m1: MassFunction, m2: MassFunction) -> MassFunction:
    """The unnormalised conjunctive rule: m12(A) = Σ_{B∩C=A} m1(B) m2(C), for every A including ∅.

    The conflict K = m12(∅) stays on the empty set (the numerator of eq. 4.9); the result allows
    mass on ∅.
    """
    f = _same_frame(m1, m2)
    q = _joint_commonality(f, m1._m, m2._m)
    m12 = from_commonality(f._tables, q)  # type: ignore[arg-type]
    return _wrap(f, m12, max(m12.item(0), 0.0))


def dempster(m1: MassFunction, m2: MassFunction) -> MassFunction:
    """Dempster's rule (eq. 4.9): the conjunctive rule normalised by 1 − K, m12(∅) = 0.

    Raises
    ------
    TotalConflictError
        The sources are in total conflict: 1 − K < `TOTAL_CONFLICT_TOLERANCE`.
    """
    f = _same_frame(m1, m2)
    q = _joint_commonality(f, m1._m, m2._m)
    t: FrameTables = f._tables  # type: ignore[assignment]
    k = max(t.parity.dot(q), 0.0)  # K = m12(∅) = Σ_A (-1)^|A| q12(A)
    if 1.0 - k < TOTAL_CONFLICT_TOLERANCE:
        raise TotalConflictError(_total_conflict_message(f, (m1, m2), k))
    m12 = from_commonality(t, q, 1.0 / (1.0 - k))  # Σ_{B∩C=A} m1(B) m2(C) / (1 - K)
    m12[0] = 0.0
    return _wrap(f, m12, float(k))


def yager(m1: MassFunction, m2: MassFunction) -> MassFunction:
    """Yager's rule (eq. 4.10): the conjunctive rule with the conflict K moved to Ω, m12(∅) = 0."""
    f = _same_frame(m1, m2)
    q = _joint_commonality(f, m1._m, m2._m)
    m12 = from_commonality(f._tables, q)  # type: ignore[arg-type]
    k = max(m12.item(0), 0.0)
    m12[-1] += k  # m12(Ω) = Σ_{B∩C=Ω} m1(B) m2(C) + Σ_{B∩C=∅} m1(B) m2(C)
    m12[0] = 0.0
    return _wrap(f, m12, k)


def combine(masses: Sequence[MassFunction], *, rule: str = "dempster") -> MassFunction:
    """Combine any number of sources at once with ``rule`` ("dempster", "yager", "conjunctive").

    The joint conjunction (Π q_i in commonalities) is taken first; then Dempster normalises it
    (the same as folding `dempster` pairwise: that rule is associative), Yager moves its ∅ mass,
    the conflict of all the sources together, to Ω, and the unnormalised rule keeps it on ∅.
    Folding `yager` pairwise instead would depend on the order of the sources: a conflict moved
    to Ω by one step is claimed by the next source.

    Raises
    ------
    EvidenceError
        No sources, sources on different frames, or an unknown rule.
    TotalConflictError
        Dempster's rule on sources in total conflict.
    """
    if rule not in RULES:
        raise EvidenceError(f"combination rule: expected one of {', '.join(RULES)}; got {rule!r}")
    masses = list(masses)
    if not masses:
        raise EvidenceError("combination: expected at least one mass function; got none")
    f = masses[0]._frame
    for m in masses[1:]:
        _same_frame(masses[0], m)
    t = f._get_tables()
    q = to_commonality(t, masses[0]._m)
    for m in masses[1:]:
        q *= to_commonality(t, m._m)
    m12 = from_commonality(t, q)
    k = max(m12.item(0), 0.0)
    if rule == "dempster":
        if 1.0 - k < TOTAL_CONFLICT_TOLERANCE:
            raise TotalConflictError(_total_conflict_message(f, masses, k))
        m12 *= 1.0 / (1.0 - k)
        m12[0] = 0.0
    elif rule == "yager":
        m12[-1] += k
        m12[0] = 0.0
    return _wrap(f, m12, k)


def conflict(m1: MassFunction, m2: MassFunction) -> float:
    """K = Σ_{B∩C=∅} m1(B) m2(C) (eq. 4.9)."""
    f = _same_frame(m1, m2)
    q = _joint_commonality(f, m1._m, m2._m)
    return max(float(f._tables.parity.dot(q)), 0.0)  # type: ignore[union-attr]


def _total_conflict_message(f: Frame, masses: Sequence[MassFunction], k: float) -> str:
    cores = " and ".join(f.label(int(np.bitwise_or.reduce(np.flatnonzero(m._read())))) for m in masses)
    return (f"Dempster's rule: total conflict K = {k:.17g}; expected K < 1 (eq. 4.9 divides by 1 - K): "
            f"no focal sets of the sources intersect (their cores: {cores}); use yager or discount "
            f"the sources")


def discount(m: MassFunction, alpha: float) -> MassFunction:
    """Discount a source of reliability ``alpha`` (eq. 4.11).

    m_α(A) = α m(A) for A ≠ Ω, m_α(Ω) = 1 − α + α m(Ω). α = 1 keeps the source; α = 0 makes it
    vacuous.
    """
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not 0.0 <= alpha <= 1.0:
        raise EvidenceError(f"discount: alpha: expected a reliability in [0, 1]; got {alpha!r}")
    a = m._m * float(alpha)
    a[-1] += 1.0 - alpha
    return _wrap(m._frame, a, 0.0)


def decide(m: MassFunction, *, epsilon1: float, epsilon2: float) -> int | None:
    """The decision rule of eq. 4.21: the set A1 ≠ Ω of largest mass, or None (no decision).

    A1 and A2 are the sets of largest and second-largest mass among the non-empty proper subsets
    of Ω; A1 is decided when m(A1) − m(A2) > ε1, m(A1) > m(Ω) and m(Ω) < ε2. A tie for the largest
    mass is never decided. A1 may be a union of hypotheses; callers wanting one hypothesis check
    ``a1 & (a1 - 1) == 0``.
    """
    for name, eps in (("epsilon1", epsilon1), ("epsilon2", epsilon2)):
        if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not 0.0 <= eps <= 1.0:
            raise EvidenceError(f"decision rule: {name}: expected a number in [0, 1]; got {eps!r}")
    a = m._read()
    if a.size < 4:  # a one-hypothesis frame has no non-empty proper subset
        return None
    inner = a[1:-1]
    i1 = int(np.argmax(inner))
    m1 = float(inner[i1])
    m2 = float(np.max(np.delete(inner, i1))) if inner.size > 1 else 0.0
    m_omega = float(a[-1])
    if m1 - m2 > epsilon1 and m1 > m_omega and m_omega < epsilon2:
        return i1 + 1
    return None
