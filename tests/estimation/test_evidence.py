"""Closed-form checks and error cases of labdrone.estimation.evidence (thesis §4.5)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from labdrone.estimation.evidence import (
    EvidenceError,
    Frame,
    MassFunction,
    TotalConflictError,
    combine,
    conflict,
    conjunctive,
    decide,
    dempster,
    discount,
    yager,
)

# Closed forms below are a handful of products of decimals: 1e-12 leaves room for the rounding
# of the commonality / Möbius transforms (a few 1e-16) and nothing else.
ATOL = 1e-12

ZADEH = Frame(["meningitis", "concussion", "tumour"])


def zadeh_sources() -> tuple[MassFunction, MassFunction]:
    m1 = MassFunction(ZADEH, {"meningitis": 0.99, "tumour": 0.01})
    m2 = MassFunction(ZADEH, {"concussion": 0.99, "tumour": 0.01})
    return m1, m2


def test_zadeh_example_dempster_is_certain_of_the_unlikely_tumour():
    """Zadeh's example: Dempster's rule gives m(tumour) = 1 from two sources that both find it unlikely."""
    m1, m2 = zadeh_sources()
    m = dempster(m1, m2)
    assert m["tumour"] == pytest.approx(1.0, abs=ATOL)
    assert m.conflict == pytest.approx(0.9999, abs=ATOL)
    assert m[ZADEH.omega] == pytest.approx(0.0, abs=ATOL)


def test_zadeh_example_yager_moves_the_conflict_to_omega():
    """Zadeh's example under Yager's rule (eq. 4.10): m(tumour) = 0.0001, m(Ω) = K = 0.9999."""
    m1, m2 = zadeh_sources()
    m = yager(m1, m2)
    assert m["tumour"] == pytest.approx(1e-4, abs=ATOL)
    assert m[ZADEH.omega] == pytest.approx(0.9999, abs=ATOL)
    assert m.conflict == pytest.approx(0.9999, abs=ATOL)
    assert m[0] == 0.0
    assert sum(m.masses) == pytest.approx(1.0, abs=ATOL)


def test_dempster_two_simple_supports_closed_form():
    """Two simple supports on different singletons: K = 0.42 and the rest renormalised by 0.58 (eq. 4.9)."""
    f = Frame(["a", "b", "c"])
    m = dempster(MassFunction.simple(f, "a", 0.6), MassFunction.simple(f, "b", 0.7))
    assert m.conflict == pytest.approx(0.42, abs=ATOL)
    assert m["a"] == pytest.approx(0.6 * 0.3 / 0.58, abs=ATOL)
    assert m["b"] == pytest.approx(0.4 * 0.7 / 0.58, abs=ATOL)
    assert m[f.omega] == pytest.approx(0.4 * 0.3 / 0.58, abs=ATOL)
    assert m[("a", "b")] == pytest.approx(0.0, abs=ATOL)


def test_dempster_of_nested_sets_keeps_the_intersection():
    """{a,b} with {b,c} intersect in {b}: no conflict, m({b}) = product of the masses."""
    f = Frame(["a", "b", "c"])
    m = dempster(MassFunction.simple(f, ("a", "b"), 0.5), MassFunction.simple(f, ("b", "c"), 0.8))
    assert m.conflict == pytest.approx(0.0, abs=ATOL)
    assert m["b"] == pytest.approx(0.4, abs=ATOL)
    assert m[("a", "b")] == pytest.approx(0.1, abs=ATOL)
    assert m[("b", "c")] == pytest.approx(0.4, abs=ATOL)
    assert m[f.omega] == pytest.approx(0.1, abs=ATOL)


def test_unnormalised_conjunctive_keeps_conflict_on_the_empty_set():
    """The unnormalised rule puts K on ∅ and its masses still sum to 1."""
    f = Frame(["a", "b"])
    m = conjunctive(MassFunction.simple(f, "a", 0.6), MassFunction.simple(f, "b", 0.7))
    assert m[0] == pytest.approx(0.42, abs=ATOL)
    assert m.conflict == pytest.approx(0.42, abs=ATOL)
    assert sum(m.masses) == pytest.approx(1.0, abs=ATOL)
    assert conflict(MassFunction.simple(f, "a", 0.6), MassFunction.simple(f, "b", 0.7)) == pytest.approx(0.42, abs=ATOL)


def test_total_conflict_is_a_clear_value_error():
    """Dempster's rule on categorical sources on different hypotheses raises TotalConflictError (a ValueError)."""
    f = Frame(["flow", "bored"])
    a = MassFunction(f, {"flow": 1.0})
    b = MassFunction(f, {"bored": 1.0})
    with pytest.raises(TotalConflictError, match=r"total conflict K = 1.*\{flow\} and \{bored\}"):
        dempster(a, b)
    with pytest.raises(ValueError):
        combine([a, b], rule="dempster")
    assert yager(a, b)[f.omega] == pytest.approx(1.0, abs=ATOL)  # Yager is defined there


def test_masses_not_summing_to_one_are_refused_with_the_sum():
    """A mass function summing to 0.9 is refused, the message giving the sum and the tolerance."""
    f = Frame(["flow", "bored"])
    with pytest.raises(EvidenceError, match=r"sum to 0\.9.*expected 1 within 1e-09"):
        MassFunction(f, {"flow": 0.5, "bored": 0.4})
    MassFunction(f, {"flow": 0.5, "bored": 0.5 + 5e-10})  # inside the stated tolerance


def test_negative_mass_is_refused_naming_the_set():
    """A negative mass is refused; the message names the set by its hypotheses and gives the value."""
    f = Frame(["flow", "bored", "confused"])
    with pytest.raises(EvidenceError, match=r"mass of \{bored, confused\}.*got -0\.1"):
        MassFunction(f, {("bored", "confused"): -0.1, "flow": 1.1})
    with pytest.raises(EvidenceError, match=r"mass of \{flow\}.*got nan"):
        MassFunction.from_array(f, np.array([0, np.nan, 0, 0, 0, 0, 0, 1.0]))


def test_unknown_hypothesis_name_is_refused_listing_the_frame():
    """An unknown name is refused; the message lists the frame's hypotheses."""
    f = Frame(["flow", "bored"])
    with pytest.raises(EvidenceError, match=r"unknown hypothesis 'borred'; expected one of flow, bored"):
        MassFunction(f, {"borred": 1.0})
    with pytest.raises(EvidenceError, match=r"unknown hypothesis"):
        f.mask(["flow", "happy"])


def test_mass_on_the_empty_set_is_refused_unless_allowed():
    """Mass on ∅ is refused by default and accepted with allow_empty (an open-world mass function)."""
    f = Frame(["a", "b"])
    with pytest.raises(EvidenceError, match=r"mass of ∅: expected 0"):
        MassFunction(f, {(): 0.2, "a": 0.8})
    m = MassFunction(f, {(): 0.2, "a": 0.8}, allow_empty=True)
    assert m[0] == 0.2


def test_set_given_twice_and_bad_frames_are_refused():
    """The same set under two spellings, a 17-hypothesis frame and duplicate names are refused."""
    f = Frame(["a", "b", "c"])
    with pytest.raises(EvidenceError, match=r"\{a, b\}: the set is given twice"):
        MassFunction(f, {("a", "b"): 0.5, ("b", "a"): 0.5})
    with pytest.raises(EvidenceError, match=r"1 to 16 hypotheses; got 17"):
        Frame([f"h{i}" for i in range(17)])
    with pytest.raises(EvidenceError, match=r"unique.*'a' twice"):
        Frame(["a", "b", "a"])
    with pytest.raises(EvidenceError, match=r"one frame"):
        dempster(MassFunction.vacuous(f), MassFunction.vacuous(Frame(["a", "c"])))


def test_belief_plausibility_commonality_closed_form():
    """bel (eq. 4.7), pl (eq. 4.8) and q of a three-set mass function, by hand."""
    f = Frame(["a", "b", "c"])
    m = MassFunction(f, {"a": 0.2, ("a", "b"): 0.3, ("b", "c"): 0.1, f.omega: 0.4})
    assert m.belief(("a", "b")) == pytest.approx(0.5, abs=ATOL)
    assert m.belief("b") == pytest.approx(0.0, abs=ATOL)
    assert m.plausibility("b") == pytest.approx(0.8, abs=ATOL)
    assert m.plausibility("c") == pytest.approx(0.5, abs=ATOL)
    assert m.commonality("b") == pytest.approx(0.8, abs=ATOL)
    assert m.commonality(("a", "b")) == pytest.approx(0.7, abs=ATOL)
    assert m.commonality(0) == pytest.approx(1.0, abs=ATOL)


def test_pignistic_shares_each_mass_equally_among_its_hypotheses():
    """BetP of the same mass function: a = .2 + .15 + .4/3, b = .15 + .05 + .4/3, c = .05 + .4/3."""
    f = Frame(["a", "b", "c"])
    m = MassFunction(f, {"a": 0.2, ("a", "b"): 0.3, ("b", "c"): 0.1, f.omega: 0.4})
    np.testing.assert_allclose(m.pignistic(), [0.35 + 0.4 / 3, 0.2 + 0.4 / 3, 0.05 + 0.4 / 3], atol=ATOL)


def test_discount_follows_eq_4_11():
    """m_α(A) = α m(A), m_α(Ω) = 1 − α + α m(Ω) for α = 0.6."""
    f = Frame(["a", "b"])
    m = discount(MassFunction(f, {"a": 0.5, "b": 0.3, f.omega: 0.2}), 0.6)
    assert m["a"] == pytest.approx(0.3, abs=ATOL)
    assert m["b"] == pytest.approx(0.18, abs=ATOL)
    assert m[f.omega] == pytest.approx(0.4 + 0.12, abs=ATOL)
    with pytest.raises(EvidenceError, match=r"alpha.*\[0, 1\]; got 1.5"):
        discount(m, 1.5)


def test_n_source_yager_differs_from_folding_it_pairwise():
    """Yager's rule is not associative: the joint rule and a pairwise fold disagree, the fold by order."""
    f = Frame(["flow", "bored", "delighted"])
    face = MassFunction.simple(f, "flow", 0.8)
    away = MassFunction.simple(f, "bored", 0.8)
    smile = MassFunction.simple(f, "delighted", 0.8)
    joint = combine([face, away, smile], rule="yager")
    fold_a = yager(yager(face, away), smile)
    fold_b = yager(yager(smile, face), away)
    assert not fold_a.allclose(fold_b, atol=1e-3)
    # the joint rule: each singleton keeps 0.8 * 0.2 * 0.2; the rest is conflict or Ω
    for name in ("flow", "bored", "delighted"):
        assert joint[name] == pytest.approx(0.8 * 0.04, abs=ATOL)
    assert joint[f.omega] == pytest.approx(1.0 - 3 * 0.032, abs=ATOL)


def test_decide_epsilon1_needs_a_margin_over_the_second_set():
    """Eq. 4.21: with m(A1) − m(A2) = 0.15 the rule decides for ε1 = 0.1 and not for ε1 = 0.2."""
    f = Frame(["flow", "bored", "confused"])
    m = MassFunction(f, {"flow": 0.5, "bored": 0.35, f.omega: 0.15})
    assert decide(m, epsilon1=0.1, epsilon2=0.3) == f.mask("flow")
    assert decide(m, epsilon1=0.2, epsilon2=0.3) is None


def test_decide_epsilon2_bounds_the_ignorance():
    """Eq. 4.21: m(Ω) = 0.25 blocks a decision for ε2 = 0.2 and allows it for ε2 = 0.3."""
    f = Frame(["flow", "bored", "confused"])
    m = MassFunction(f, {"flow": 0.6, "bored": 0.15, f.omega: 0.25})
    assert decide(m, epsilon1=0.2, epsilon2=0.2) is None
    assert decide(m, epsilon1=0.2, epsilon2=0.3) == f.mask("flow")


def test_decide_needs_a1_above_omega_and_refuses_ties():
    """Eq. 4.21: no decision when m(A1) <= m(Ω), or when two sets share the largest mass."""
    f = Frame(["flow", "bored", "confused"])
    above_omega = MassFunction(f, {"flow": 0.45, f.omega: 0.55})
    assert decide(above_omega, epsilon1=0.1, epsilon2=1.0) is None
    tie = MassFunction(f, {"flow": 0.45, "bored": 0.45, f.omega: 0.1})
    assert decide(tie, epsilon1=0.0, epsilon2=1.0) is None
    union = MassFunction(f, {("bored", "confused"): 0.9, f.omega: 0.1})
    assert decide(union, epsilon1=0.2, epsilon2=0.3) == f.mask(("bored", "confused"))


def test_mass_function_is_immutable_and_pickles():
    """Attributes cannot be set, the masses cannot be written, and a pickle round trip keeps the masses."""
    f = Frame(["a", "b"])
    m = dempster(MassFunction.simple(f, "a", 0.6), MassFunction.simple(f, "b", 0.3))
    with pytest.raises(AttributeError):
        m.conflict = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        m.masses[1] = 0.5
    back = pickle.loads(pickle.dumps(m))
    assert back.allclose(m, atol=0.0) and back.conflict == m.conflict and back.frame == f


def test_frame_names_and_labels_round_trip():
    """mask → names → mask is the identity, and labels read as sets."""
    f = Frame(["flow", "bored", "frustrated"])
    for k in range(f.size):
        assert f.mask(f.names_of(k)) == k
    assert f.label(0) == "∅" and f.label(f.omega) == "Ω" and f.label(0b101) == "{flow, frustrated}"
    assert repr(MassFunction.simple(f, "bored", 0.25)) == "MassFunction({bored}: 0.25, Ω: 0.75)"
