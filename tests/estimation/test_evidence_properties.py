"""Properties of the evidence operations (hypothesis), and a cross-check against a naive double loop."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from labdrone.estimation.evidence import (
    Frame,
    MassFunction,
    combine,
    conjunctive,
    decide,
    dempster,
    discount,
    yager,
)
from labdrone.estimation.evidence_sets import MATRIX_MAX_HYPOTHESES

FRAMES = {n: Frame([f"h{i}" for i in range(n)]) for n in range(1, 10)}

# derandomize=True: the examples are the same on every run (seeded from each test).
# Masses are sums of a few dozen products of numbers in [0, 1]: 1e-12 is far above their rounding
# (about 1e-16 per operation) and far below any modelling difference.
ATOL = 1e-12
# Dempster's rule divides by 1 - K; the 1e-9 of the brief holds while 1 - K >= 1e-3 (rounding of
# 1e-16 amplified 1e3 times, twice in a chain of two combinations).
MIN_AGREEMENT = 1e-3


@st.composite
def mass_functions(draw, n: int | None = None, max_focal: int = 12) -> MassFunction:
    """A random normal mass function: up to ``max_focal`` focal sets with random positive masses."""
    if n is None:
        n = draw(st.integers(1, 5))
    f = FRAMES[n]
    masks = draw(st.lists(st.integers(1, f.omega), min_size=1, max_size=max_focal, unique=True))
    weights = draw(st.lists(st.floats(0.01, 1.0), min_size=len(masks), max_size=len(masks)))
    total = sum(weights)
    return MassFunction(f, {k: w / total for k, w in zip(masks, weights)})


@st.composite
def pairs(draw, max_n: int = 5) -> tuple[MassFunction, MassFunction]:
    n = draw(st.integers(1, max_n))
    return draw(mass_functions(n)), draw(mass_functions(n))


@st.composite
def triples(draw) -> tuple[MassFunction, MassFunction, MassFunction]:
    n = draw(st.integers(1, 5))
    return draw(mass_functions(n)), draw(mass_functions(n)), draw(mass_functions(n))


def naive_conjunctive(m1: MassFunction | np.ndarray, m2: MassFunction) -> np.ndarray:
    """The textbook double loop over focal sets: m12[B & C] += m1(B) m2(C) (m1 may be a vector)."""
    a = m1.masses if isinstance(m1, MassFunction) else m1
    out = np.zeros(m2.frame.size)
    for b in np.flatnonzero(a):
        for c, y in m2.focal_sets():
            out[b & c] += a[b] * y
    return out


@settings(max_examples=300, deadline=None, derandomize=True)
@given(pairs(max_n=9))
def test_conjunctive_matches_a_naive_double_loop(pair):
    """The commonality/Möbius combination equals the double loop over focal sets (matrix and butterfly paths)."""
    m1, m2 = pair
    np.testing.assert_allclose(conjunctive(m1, m2).masses, naive_conjunctive(m1, m2), atol=ATOL, rtol=0)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.data())
def test_butterfly_path_matches_the_naive_loop(data):
    """Frames above the matrix threshold (fast Möbius transform) agree with the double loop too."""
    n = data.draw(st.integers(MATRIX_MAX_HYPOTHESES + 1, 9))
    m1, m2 = data.draw(mass_functions(n, max_focal=30)), data.draw(mass_functions(n, max_focal=30))
    np.testing.assert_allclose(conjunctive(m1, m2).masses, naive_conjunctive(m1, m2), atol=ATOL, rtol=0)
    naive = naive_conjunctive(m1, m2)
    assume(1.0 - naive[0] >= MIN_AGREEMENT)
    expected = naive / (1.0 - naive[0])
    expected[0] = 0.0
    np.testing.assert_allclose(dempster(m1, m2).masses, expected, atol=1e-9, rtol=0)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(pairs())
def test_dempster_is_commutative(pair):
    """dempster(a, b) = dempster(b, a) within 1e-9."""
    a, b = pair
    k = naive_conjunctive(a, b)[0]
    assume(1.0 - k >= MIN_AGREEMENT)
    assert dempster(a, b).allclose(dempster(b, a), atol=1e-9)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(triples())
def test_dempster_is_associative(triple):
    """dempster(dempster(a, b), c) = dempster(a, dempster(b, c)) = combine([a, b, c]) within 1e-9."""
    a, b, c = triple
    k_abc = naive_conjunctive(naive_conjunctive(a, b), c)[0]
    assume(1.0 - k_abc >= MIN_AGREEMENT)  # then no partial combination is in total conflict either
    left = dempster(dempster(a, b), c)
    right = dempster(a, dempster(b, c))
    assert left.allclose(right, atol=1e-9)
    assert left.allclose(combine([a, b, c], rule="dempster"), atol=1e-9)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(pairs())
def test_yager_puts_the_conflict_on_omega_and_keeps_total_mass_one(pair):
    """Yager (eq. 4.10): m(∅) = 0, m(Ω) = conjunctive m(Ω) + K, other sets as the conjunctive rule, sum 1."""
    a, b = pair
    naive = naive_conjunctive(a, b)
    y = yager(a, b).masses
    omega = a.frame.omega
    assert y[0] == 0.0
    assert abs(y[omega] - (naive[omega] + naive[0])) <= ATOL
    np.testing.assert_allclose(y[1:omega], naive[1:omega], atol=ATOL, rtol=0)
    assert abs(y.sum() - 1.0) <= ATOL
    assert abs(yager(a, b).conflict - naive[0]) <= ATOL


@settings(max_examples=200, deadline=None, derandomize=True)
@given(mass_functions())
def test_discount_one_is_identity_and_zero_is_vacuous(m):
    """Eq. 4.11: α = 1 keeps the mass function, α = 0 gives the vacuous one."""
    assert discount(m, 1.0).allclose(m, atol=ATOL)
    assert discount(m, 0.0).allclose(MassFunction.vacuous(m.frame), atol=ATOL)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(mass_functions())
def test_belief_below_pignistic_below_plausibility_on_singletons(m):
    """bel({h}) <= BetP(h) <= pl({h}) for every hypothesis, and BetP sums to 1."""
    p = m.pignistic()
    for i, s in enumerate(m.frame.singletons()):
        assert m.belief(s) - ATOL <= p[i] <= m.plausibility(s) + ATOL
    assert abs(p.sum() - 1.0) <= ATOL


@settings(max_examples=200, deadline=None, derandomize=True)
@given(mass_functions())
def test_vacuous_is_the_neutral_element(m):
    """Combining with total ignorance changes nothing under Dempster and Yager, with K = 0."""
    v = MassFunction.vacuous(m.frame)
    assert dempster(m, v).allclose(m, atol=ATOL) and yager(v, m).allclose(m, atol=ATOL)
    assert dempster(m, v).conflict <= ATOL


@settings(max_examples=200, deadline=None, derandomize=True)
@given(mass_functions(), st.floats(0.0, 0.5), st.floats(0.0, 1.0))
def test_a_decision_satisfies_eq_4_21(m, eps1, eps2):
    """Whenever decide returns A1, A1 is a proper non-empty subset with the three conditions of eq. 4.21."""
    a1 = decide(m, epsilon1=eps1, epsilon2=eps2)
    if a1 is None:
        return
    masses = m.masses
    omega = m.frame.omega
    assert 0 < a1 < omega
    others = np.delete(masses[1:omega], a1 - 1)
    assert masses[a1] - (others.max() if others.size else 0.0) > eps1
    assert masses[a1] > masses[omega] and masses[omega] < eps2
