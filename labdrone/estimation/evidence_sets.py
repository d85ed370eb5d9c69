"""The frame of discernment of the Dempster–Shafer evidence (`labdrone.estimation.evidence`).

A `Frame` names up to `MAX_HYPOTHESES` mutually exclusive hypotheses (thesis §4.5); a set of them
(a focal set) is an integer bit mask, bit ``i`` standing for ``frame.names[i]``. The frame turns
the set specifications callers write (a mask, a name, names) into masks and back into labels,
and it keeps the per-frame constants that mass functions are combined with: `FrameTables` (mask
indices, popcounts, the parity (-1)^|A| and, up to `MATRIX_MAX_HYPOTHESES` hypotheses, the
commonality and Möbius transform matrices) and the transforms themselves, `to_commonality` and
`from_commonality` (matrix-vector products through BLAS on small frames, the O(n 2^n) butterfly
above).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray
# alpha * A @ x for a Fortran-ordered A: less call overhead than ndarray.dot on 32 x 32
from scipy.linalg.blas import dgemv as _dgemv

__all__ = [
    "MAX_HYPOTHESES",
    "MATRIX_MAX_HYPOTHESES",
    "SetSpec",
    "EvidenceError",
    "Frame",
    "FrameTables",
    "to_commonality",
    "from_commonality",
]

MAX_HYPOTHESES = 16
"""Largest frame: a dense mass vector then has 65 536 entries."""

MATRIX_MAX_HYPOTHESES = 7
"""Frames up to this size combine through precomputed transform matrices (128 × 128 at most)."""

SetSpec = int | str | Iterable[str]
"""A set of hypotheses: a bit mask, one hypothesis name, or an iterable of names."""


class EvidenceError(ValueError):
    """A frame, set or mass function that cannot be used; the message names it and what was expected."""


# --------------------------------------------------------------------------------------------
# Frame
# --------------------------------------------------------------------------------------------


class Frame:
    """A frame of discernment Ω: up to `MAX_HYPOTHESES` named, mutually exclusive hypotheses.

    Parameters
    ----------
    names
        The hypotheses, in bit order: ``names[i]`` is bit ``1 << i`` of a focal-set mask.

    Frames compare equal when their names are equal (in order). The transform tables are built
    once per frame, on first use.
    """

    __slots__ = ("_names", "_index", "_tables")

    def __init__(self, names: Iterable[str]) -> None:
        names = tuple(names)
        if not 1 <= len(names) <= MAX_HYPOTHESES:
            raise EvidenceError(f"frame: expected 1 to {MAX_HYPOTHESES} hypotheses; got {len(names)}")
        for i, name in enumerate(names):
            if not isinstance(name, str) or not name.strip():
                raise EvidenceError(f"frame: hypothesis {i}: expected a non-empty name; got {name!r}")
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise EvidenceError(f"frame: expected unique hypothesis names; got {dup!r} twice")
        object.__setattr__(self, "_names", names)
        object.__setattr__(self, "_index", {n: i for i, n in enumerate(names)})
        object.__setattr__(self, "_tables", None)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("Frame is immutable")

    def __eq__(self, other: object) -> bool:
        return self is other or (isinstance(other, Frame) and self._names == other._names)

    def __hash__(self) -> int:
        return hash(self._names)

    def __repr__(self) -> str:
        return f"Frame({list(self._names)!r})"

    @property
    def names(self) -> tuple[str, ...]:
        """The hypotheses in bit order."""
        return self._names

    @property
    def n(self) -> int:
        """Number of hypotheses."""
        return len(self._names)

    @property
    def size(self) -> int:
        """Number of subsets, 2**n: the length of a dense mass vector."""
        return 1 << len(self._names)

    @property
    def omega(self) -> int:
        """The mask of the whole frame Ω."""
        return (1 << len(self._names)) - 1

    def mask(self, spec: SetSpec) -> int:
        """The bit mask of a set given as a mask, one hypothesis name, or an iterable of names.

        Raises
        ------
        EvidenceError
            An unknown name, or a mask outside ``[0, 2**n)``.
        """
        if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
            if not 0 <= spec <= self.omega:
                raise EvidenceError(f"set mask {spec}: expected an integer in [0, {self.omega}] for a "
                                    f"frame of {self.n} hypotheses")
            return int(spec)
        names = (spec,) if isinstance(spec, str) else spec
        try:
            items = list(names)
        except TypeError:
            raise EvidenceError(f"set {spec!r}: expected a mask, a hypothesis name or names") from None
        m = 0
        for name in items:
            i = self._index.get(name) if isinstance(name, str) else None
            if i is None:
                raise EvidenceError(f"unknown hypothesis {name!r}; expected one of {', '.join(self._names)}")
            m |= 1 << i
        return m

    def names_of(self, mask: int) -> tuple[str, ...]:
        """The hypothesis names in ``mask``, in frame order."""
        mask = self.mask(mask)
        return tuple(n for i, n in enumerate(self._names) if mask >> i & 1)

    def label(self, mask: int) -> str:
        """``"{flow, bored}"`` for a set; ``"∅"`` for the empty set and ``"Ω"`` for the frame."""
        mask = self.mask(mask)
        if mask == 0:
            return "∅"
        if mask == self.omega:
            return "Ω"
        return "{" + ", ".join(self.names_of(mask)) + "}"

    def singletons(self) -> tuple[int, ...]:
        """The masks of the single hypotheses, in frame order."""
        return tuple(1 << i for i in range(self.n))

    def __reduce__(self):
        return (Frame, (self._names,))

    def _get_tables(self) -> FrameTables:
        if self._tables is None:
            object.__setattr__(self, "_tables", FrameTables(self.n))
        return self._tables  # type: ignore[return-value]


class FrameTables:
    """Per-frame constants: mask indices, popcounts, and (small frames) the transform matrices.

    ``zeta`` maps m to its commonality q (q = Z m, Z[a, b] = 1 for b ⊇ a), ``mobius`` is its
    inverse (entries (-1)^|b \\ a| on b ⊇ a); both Fortran-ordered for BLAS ``dgemv``.
    ``parity`` is (-1)^|A|: m(∅) = Σ_A (-1)^|A| q(A).
    """

    __slots__ = ("n", "index", "popcount", "parity", "zeta", "mobius")

    def __init__(self, n: int) -> None:
        size = 1 << n
        self.n = n
        self.index = np.arange(size, dtype=np.int64)
        pc = np.zeros(size, dtype=np.int64)
        for i in range(n):
            pc += (self.index >> i) & 1
        self.popcount = pc
        self.parity = 1.0 - 2.0 * (pc & 1)
        self.zeta: NDArray[np.float64] | None = None
        self.mobius: NDArray[np.float64] | None = None
        if n <= MATRIX_MAX_HYPOTHESES:
            idx = self.index
            sup = (idx[None, :] & idx[:, None]) == idx[:, None]  # sup[a, b]: b ⊇ a
            self.zeta = np.asfortranarray(sup.astype(np.float64))
            self.mobius = np.asfortranarray(np.where(sup, 1.0 - 2.0 * ((pc[None, :] - pc[:, None]) & 1), 0.0))


def to_commonality(t: FrameTables, m: NDArray[np.float64]) -> NDArray[np.float64]:
    """q(A) = Σ_{B⊇A} m(B), shape (2**n,): superset sums; a new array."""
    if t.zeta is not None:
        return _dgemv(1.0, t.zeta, m)
    q = m.copy()
    for i in range(t.n):
        v = q.reshape(-1, 2, 1 << i)  # axis 1 is bit i
        v[:, 0, :] += v[:, 1, :]
    return q


def from_commonality(t: FrameTables, q: NDArray[np.float64], scale: float = 1.0) -> NDArray[np.float64]:
    """``scale`` times the Möbius inverse of `to_commonality`: m(A) = Σ_{B⊇A} (-1)^|B\\A| q(B)."""
    if t.mobius is not None:
        return _dgemv(scale, t.mobius, q)
    m = q * scale
    for i in range(t.n):
        v = m.reshape(-1, 2, 1 << i)
        v[:, 0, :] -= v[:, 1, :]
    return m
