"""Differential test: random trees ticked by BehaviorTree.CPP (behaviortreepy) and by labdrone.bt
give the same trace, or a difference that docs/bt_mapping.md lists ("Differences found by the
differential test").

Trees are drawn by hypothesis (derandomised: the same trees every run) over the deterministic
built-ins — Sequence, SequenceWithMemory, ReactiveSequence, Fallback, ReactiveFallback,
Parallel, IfThenElse, WhileDoElse, Inverter, ForceSuccess, ForceFailure, Repeat,
RetryUntilSuccessful, KeepRunningUntilFailure, Precondition, Script, ScriptCondition,
SetBlackboard, AlwaysSuccess/Failure — with the pre/post-condition attributes and scripts over
three integer entries. ``python tests/bt/test_differential.py N`` prints the figures for N trees.

A trace is what an observer of the tree sees after each tick: the root's status (SKIPPED
included) and the integer entries ``a, b, c`` of the root blackboard (all three start at 0).
An engine that throws out of a tick (BT.CPP) or counts a script error in it (LabDrone, which
makes the node FAILURE instead) marks the tick as an error. The first tick where the traces
differ is given to the documented differences (`DIFFERENCES`): one that explains it checks that
LabDrone did what docs/bt_mapping.md says; no explanation is an undocumented difference.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from py_trees.common import Status

from labdrone.bt import script as script_module
from labdrone.bt.builder import build_tree
from labdrone.bt.errors import TreeError
from labdrone.bt.registry import NodeRegistry, Services
from labdrone.bt.skipping import SKIPPED, outcome
from labdrone.bt.xmldoc import load_document

ENTRIES = ("a", "b", "c")
TICKS = 8
LOAD_ERROR = "LOAD_ERROR"


@dataclass(frozen=True)
class Tick:
    """One tick seen from outside: root status name (or ``ERROR``), entry values, error text."""

    status: str
    entries: tuple
    error: str = ""
    notes: frozenset = frozenset()  # LabDrone: feedback of the nodes skipped in this tick


@dataclass
class Trace:
    ticks: list[Tick] = field(default_factory=list)
    load_error: str = ""


def btcpp_trace(xml: str, btpy) -> Trace:
    """Tick ``xml`` with BehaviorTree.CPP (``tick_exactly_once``: no wake-up re-ticks)."""
    factory = btpy.BehaviorTreeFactory()
    bb = btpy.Blackboard.create()
    for key in ENTRIES:
        bb.set_int(key, 0)
    try:
        tree = factory.create_tree_from_text(xml, bb)
    except Exception as exc:  # noqa: BLE001 - the binding raises RuntimeError and others
        return Trace(load_error=str(exc))
    trace = Trace()
    root_bb = tree.root_blackboard()
    for _ in range(TICKS):
        try:
            status, error = tree.tick_exactly_once().name, ""
        except Exception as exc:  # noqa: BLE001
            status, error = "ERROR", str(exc)
        entries = []
        for key in ENTRIES:
            try:
                entries.append(root_bb.get_double(key))
            except Exception:  # noqa: BLE001 - an entry left empty by a failed assignment
                entries.append(None)
        trace.ticks.append(Tick(status, tuple(entries), error))
        if error:
            break
    return trace


class _ErrorCounter:
    """Counts the script errors LabDrone catches (each one is a FAILURE where BT.CPP throws)."""

    def __init__(self):
        self.count = 0
        self.messages: list[str] = []
        self._saved = (script_module.Script.run, script_module.Script.test)

    def __enter__(self):
        counter = self

        def counting(method):
            def wrapper(self, bb):
                try:
                    return method(self, bb)
                except script_module.ScriptError as exc:
                    if not getattr(exc, "counted", False):
                        exc.counted = True
                        counter.count += 1
                        counter.messages.append(str(exc))
                    raise
            return wrapper
        script_module.Script.run = counting(self._saved[0])
        script_module.Script.test = counting(self._saved[1])
        return self

    def __exit__(self, *exc):
        script_module.Script.run, script_module.Script.test = self._saved


_TMP = tempfile.mkdtemp(prefix="labdrone-differential-")


def labdrone_trace(xml: str) -> tuple[Trace, object]:
    """Tick ``xml`` with labdrone.bt; the trace and the built tree (None if it did not load)."""
    path = os.path.join(_TMP, "tree.xml")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(xml)
    try:
        from labdrone.bt.blackboard import Blackboard
        bb = Blackboard()
        for key in ENTRIES:
            bb.set(key, 0)
        tree = build_tree(load_document(path), registry=_REGISTRY, services=Services(), blackboard=bb)
    except TreeError as exc:
        return Trace(load_error=str(exc)), None
    trace = Trace()
    with _ErrorCounter() as errors:
        for _ in range(TICKS):
            before = errors.count
            for node in tree.root.iterate():
                node.feedback_message = ""
            tree.root.tick_once()
            status = outcome(tree.root)
            name = "IDLE" if status == Status.INVALID else status.name
            entries = []
            for key in ENTRIES:
                try:
                    v = tree.blackboard.get(key)
                    entries.append(float(v) if isinstance(v, (int, float)) else v)
                except KeyError:
                    entries.append(None)
            error = "; ".join(errors.messages[before:])
            notes = frozenset(n.feedback_message for n in tree.root.iterate() if outcome(n) is SKIPPED)
            trace.ticks.append(Tick(name, tuple(entries), error, notes))
    return trace, tree


_REGISTRY = NodeRegistry.builtin()


@dataclass(frozen=True)
class Case:
    xml: str
    bt: Trace
    ld: Trace
    tree: object
    k: int  # index of the first differing tick (-1: the load differs)


@dataclass(frozen=True)
class Difference:
    """A documented difference: ``key`` is its label in docs/bt_mapping.md; ``explains`` tells
    whether it accounts for the first difference of a case and checks LabDrone's documented
    behaviour there (raising AssertionError when LabDrone does not do what the doc says)."""

    key: str
    explains: Callable[[Case], bool]


def first_difference(bt: Trace, ld: Trace) -> int | None:
    """Index of the first tick whose observation differs, -1 for the load, None if none."""
    if bool(bt.load_error) != bool(ld.load_error):
        return -1
    if bt.load_error:
        return None
    for k, (x, y) in enumerate(zip(bt.ticks, ld.ticks)):
        if x.status == "ERROR" or y.error:  # BT.CPP's tree cannot go on after a throw
            return k
        if x.status != y.status or x.entries != y.entries:
            return k
    return None


def _has(xml: str, pattern: str) -> bool:
    return re.search(pattern, xml) is not None


# --- tree generator ---------------------------------------------------------------------------

_CMP = ("==", "!=", "<", "<=", ">", ">=")


_LEVEL = {"+": 1, "-": 1, "*": 2, "/": 2}


@st.composite
def _arith(draw, depth=0):
    """(text, level): an integer-valued expression and the precedence level of its top operator
    (3 for an operand). BT.CPP groups ``a - b - c`` as ``a - (b - c)`` (documented
    `arith-right-assoc`), so operands of the same level as their operator are parenthesised."""
    kind = draw(st.sampled_from(["lit", "lit", "name", "name", "op"] + (["neg", "paren"] if depth < 2 else [])))
    if kind == "lit" or (kind == "op" and depth >= 2):
        return str(draw(st.integers(0, 3))), 3
    if kind == "name":
        return draw(st.sampled_from(ENTRIES)), 3
    if kind == "neg":
        return "-" + draw(st.sampled_from(ENTRIES + ("1", "(a + 1)"))), 3
    if kind == "paren":
        return f"({draw(_arith(depth + 1))[0]})", 3
    op = draw(st.sampled_from(["+", "-", "*", "+", "-", "/"]))
    operands = []
    for _ in range(2):
        text, level = draw(_arith(depth + 1))
        operands.append(f"({text})" if level <= _LEVEL[op] else text)
    return f"{operands[0]} {op} {operands[1]}", _LEVEL[op]


@st.composite
def number(draw, depth=0):
    """An integer-valued expression over the entries (may make doubles: / and unary -)."""
    return draw(_arith(depth))[0]


@st.composite
def condition(draw, depth=0):
    kind = draw(st.sampled_from(["cmp", "cmp", "cmp", "lit", "not", "logic", "name"] if depth < 2 else ["cmp", "lit"]))
    if kind == "cmp":
        return f"{draw(number(1))} {draw(st.sampled_from(_CMP))} {draw(number(1))}"
    if kind == "lit":
        return draw(st.sampled_from(["true", "false"]))
    if kind == "name":
        return draw(st.sampled_from(ENTRIES))  # an int entry as a boolean: only 0 and 1 are
    if kind == "not":
        return f"!({draw(condition(depth + 1))})"
    op = draw(st.sampled_from(["&&", "||"]))
    return f"{draw(condition(depth + 1))} {op} {draw(condition(depth + 1))}"


@st.composite
def statement(draw):
    target = draw(st.sampled_from(ENTRIES))
    op = draw(st.sampled_from([":=", "=", "+=", "-=", "*=", "+=", ":="]))
    value = draw(st.one_of(number(), condition(1)) if op in (":=", "=") else number())
    return f"{target} {op} {value}"


@st.composite
def script(draw):
    return "; ".join(draw(st.lists(statement(), min_size=1, max_size=2)))


def _attr(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


@st.composite
def conditions(draw):
    """Pre/post-condition attributes of one node (mostly none)."""
    out = ""
    for name, kind in (("_skipIf", "c"), ("_successIf", "c"), ("_failureIf", "c"), ("_while", "c"),
                       ("_onSuccess", "s"), ("_onFailure", "s"), ("_post", "s")):
        if draw(st.integers(0, 13)) == 0:
            out += f' {name}="{_attr(draw(condition() if kind == "c" else script()))}"'
    return out


LEAVES = ("AlwaysSuccess", "AlwaysFailure", "Script", "ScriptCondition", "SetBlackboard")
CONTROLS = ("Sequence", "SequenceWithMemory", "ReactiveSequence", "Fallback", "ReactiveFallback", "Parallel",
            "IfThenElse", "WhileDoElse")
DECORATORS = ("Inverter", "ForceSuccess", "ForceFailure", "Repeat", "RetryUntilSuccessful",
              "KeepRunningUntilFailure", "Precondition")


@st.composite
def node(draw, depth=0):
    kind = draw(st.sampled_from(["leaf"] * 3 + (["control", "control", "decorator"] if depth < 4 else [])))
    attrs = draw(conditions())
    if kind == "leaf":
        tag = draw(st.sampled_from(LEAVES))
        if tag == "Script":
            attrs += f' code="{_attr(draw(script()))}"'
        elif tag == "ScriptCondition":
            code = draw(condition())
            if draw(st.booleans()):
                code = f"{draw(statement())}; {code}"
            attrs += f' code="{_attr(code)}"'
        elif tag == "SetBlackboard":
            src, dst = draw(st.sampled_from(ENTRIES)), draw(st.sampled_from(ENTRIES))
            attrs += f' value="{{{src}}}" output_key="{dst}"'
        return f"<{tag}{attrs}/>"
    if kind == "decorator":
        tag = draw(st.sampled_from(DECORATORS))
        if tag == "Repeat":
            attrs += f' num_cycles="{draw(st.sampled_from([-1, 0, 1, 2, 3]))}"'
        elif tag == "RetryUntilSuccessful":
            attrs += f' num_attempts="{draw(st.sampled_from([-1, 0, 1, 2, 3]))}"'
        elif tag == "Precondition":
            attrs += (f' if="{_attr(draw(condition()))}"'
                      f' else="{draw(st.sampled_from(["SUCCESS", "FAILURE", "SKIPPED", "RUNNING"]))}"')
        return f"<{tag}{attrs}>{draw(node(depth + 1))}</{tag}>"
    tag = draw(st.sampled_from(CONTROLS))
    if tag in ("IfThenElse", "WhileDoElse"):
        n = draw(st.integers(2, 3))
    else:
        n = draw(st.integers(1, 3))
    if tag == "Parallel":
        attrs += (f' success_count="{draw(st.sampled_from([-1, 1, 2, n]))}"'
                  f' failure_count="{draw(st.sampled_from([-1, 1, 2, n]))}"')
    kids = "".join(draw(node(depth + 1)) for _ in range(n))
    return f"<{tag}{attrs}>{kids}</{tag}>"


@st.composite
def document(draw):
    return f'<root BTCPP_format="4"><BehaviorTree ID="T">{draw(node())}</BehaviorTree></root>'


# --- documented differences ---------------------------------------------------------------------

def _same_after(case: Case, rewrite: Callable[[str], str]) -> bool:
    """True when the tree rewritten the same way in both engines no longer differs: the difference
    came from the construct the rewrite removed."""
    xml = rewrite(case.xml)
    if xml == case.xml:
        return False
    bt = btcpp_trace(xml, btpy)
    ld, _ = labdrone_trace(xml)
    k = first_difference(bt, ld)
    return k is None or explain(Case(xml, bt, ld, None, k), exclude=_REWRITES) is not None


def _script_error(case: Case) -> bool:
    """BT.CPP throws out of the tick on a script error; LabDrone makes the node FAILURE and goes on."""
    if case.k < 0:
        return False
    bt, ld = case.bt.ticks[case.k], case.ld.ticks[case.k]
    return bt.status == "ERROR" and bool(ld.error)


def _non_finite(case: Case) -> bool:
    """LabDrone refuses a non-finite result (x / 0, overflow); BT.CPP stores inf or nan."""
    if case.k < 0:
        return False
    ld = case.ld.ticks[case.k]
    return bool(ld.error) and ("division by zero" in ld.error or "not a finite number" in ld.error)


def _skipped_condition(case: Case) -> bool:
    """BT.CPP throws when the condition child of IfThenElse/WhileDoElse is skipped; LabDrone skips
    the node (checked: one such node says so this tick)."""
    if case.k < 0:
        return False
    bt = case.bt.ticks[case.k]
    if not (bt.status == "ERROR" and ("IfThenElseNode" in bt.error or "WhileDoElse" in bt.error)):
        return False
    assert "condition skipped" in case.ld.ticks[case.k].notes, "LabDrone did not skip the IfThenElse/WhileDoElse"
    return True


def _parallel_threshold(case: Case) -> bool:
    """A literal Parallel threshold that can never be met: LabDrone refuses the tree at load,
    BT.CPP throws when the Parallel is first ticked."""
    return case.k == -1 and "can never be met" in case.ld.load_error and not case.bt.load_error


def _memory_yield(case: Case) -> bool:
    """BT.CPP's SequenceWithMemory returns RUNNING after each child that succeeded at once (its
    wake-up signal); LabDrone's goes on as Sequence does. Checked: with Sequence in its place,
    both engines agree."""
    return "<SequenceWithMemory" in case.xml and _same_after(
        case, lambda x: x.replace("<SequenceWithMemory", "<Sequence").replace("</SequenceWithMemory", "</Sequence"))


_PRE = re.compile(r' _(?:skipIf|successIf|failureIf|while)="[^"]*"')


def _stale_condition_child(case: Case) -> bool:
    """BT.CPP does not reset the condition child of IfThenElse (no else branch, condition
    FAILURE) nor of WhileDoElse (while a branch runs), so that child's pre-conditions are not
    checked again when it is ticked again; LabDrone checks them every time the child starts.
    Checked: without pre-conditions on condition children, both engines agree."""
    def strip(xml: str) -> str:
        return re.sub(r"(<(?:IfThenElse|WhileDoElse)[^>]*><\w+)([^>]*)", lambda m: m.group(1) + _PRE.sub("", m.group(2)), xml)
    return bool(re.search(r"<(IfThenElse|WhileDoElse)", case.xml)) and _same_after(case, strip)


DIFFERENCES: tuple[Difference, ...] = (
    Difference("script-errors", _script_error),
    Difference("non-finite", _non_finite),
    Difference("skipped-condition-child", _skipped_condition),
    Difference("parallel-threshold-at-load", _parallel_threshold),
    Difference("sequence-with-memory-yield", _memory_yield),
    Difference("stale-condition-child", _stale_condition_child),
    Difference("arith-right-assoc", lambda case: False),  # the generator parenthesises: see DOCUMENTED_CASES
    Difference("setblackboard-literal", lambda case: False),  # the generator copies entries only
)
_REWRITES = ("sequence-with-memory-yield", "stale-condition-child")


def explain(case: Case, *, exclude: tuple[str, ...] = ()) -> str | None:
    """The key of the documented difference that accounts for ``case``, or None."""
    for difference in DIFFERENCES:
        if difference.key not in exclude and difference.explains(case):
            return difference.key
    return None


def run_case(xml: str) -> str:
    """'agree', a documented difference's key, or 'UNDOCUMENTED'."""
    bt = btcpp_trace(xml, btpy)
    ld, tree = labdrone_trace(xml)
    k = first_difference(bt, ld)
    if k is None:
        return "agree"
    return explain(Case(xml, bt, ld, tree, k)) or "UNDOCUMENTED"


def _show(xml: str) -> str:
    bt = btcpp_trace(xml, btpy)
    ld, _ = labdrone_trace(xml)
    return (f"{xml}\n  BT.CPP:   {[(t.status, t.entries, t.error[:60]) for t in bt.ticks]} {bt.load_error[:200]}"
            f"\n  LabDrone: {[(t.status, t.entries, t.error[:60]) for t in ld.ticks]} {ld.load_error[:200]}")


try:
    import behaviortreepy as btpy
except ImportError:  # pragma: no cover - the dev extra installs it
    btpy = None

needs_btcpp = pytest.mark.skipif(btpy is None, reason="behaviortreepy (BehaviorTree.CPP 4 Python bindings) is not "
                                 "installed: pip install behaviortreepy, or the dev extra")
TREES = 2000
_SETTINGS = dict(derandomize=True, deadline=None, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@needs_btcpp
@settings(max_examples=TREES, **_SETTINGS)
@given(document())
def test_random_trees_tick_as_btcpp(xml):
    """2000 random trees: every tick's root status and integer entries equal BT.CPP's, or the
    first difference is one docs/bt_mapping.md lists (and LabDrone does what it says there)."""
    verdict = run_case(xml)
    assert verdict != "UNDOCUMENTED", "undocumented difference from BehaviorTree.CPP:\n" + _show(xml)


def test_documented_differences_are_in_the_mapping_doc():
    """Every difference this test knows is listed, by its key, in docs/bt_mapping.md."""
    doc = open(os.path.join(os.path.dirname(__file__), "..", "..", "docs", "bt_mapping.md"), encoding="utf-8").read()
    missing = [d.key for d in DIFFERENCES if f"`{d.key}`" not in doc]
    assert not missing, f"docs/bt_mapping.md does not list {missing}"


if __name__ == "__main__":  # figures: python tests/bt/test_differential.py [N]
    import time

    n = int(sys.argv[1]) if len(sys.argv) > 1 else TREES
    verdicts: Counter = Counter()
    examples: dict[str, str] = {}

    @settings(max_examples=n, **_SETTINGS)
    @given(document())
    def survey(xml):
        verdict = run_case(xml)
        verdicts[verdict] += 1
        if verdict not in examples or len(xml) < len(examples[verdict]):
            examples[verdict] = xml

    t0 = time.perf_counter()
    survey()
    print(f"{sum(verdicts.values())} trees in {time.perf_counter() - t0:.1f} s: {dict(verdicts)}")
    if "UNDOCUMENTED" in examples:
        print(_show(examples["UNDOCUMENTED"]))


# --- each documented difference, both engines -----------------------------------------------------

def _doc(body: str) -> str:
    return f'<root BTCPP_format="4"><BehaviorTree ID="T">{body}</BehaviorTree></root>'


# key, tree, BT.CPP's first ticks (status, a, b), LabDrone's (the documented behaviour)
DOCUMENTED_CASES = [
    ("script-errors", '<Fallback><ScriptCondition code="a + \'x\' &gt; 1"/><Script code="b := 1"/></Fallback>',
     [("ERROR", 0, 0)], [("SUCCESS", 0, 1)]),
    ("non-finite", '<Fallback><ScriptCondition code="1 / a &gt; 1"/><Script code="b := 1"/></Fallback>',
     [("SUCCESS", 0, 0)], [("SUCCESS", 0, 1)]),
    ("skipped-condition-child", '<IfThenElse><AlwaysSuccess _skipIf="true"/><Script code="a := 1"/></IfThenElse>',
     [("ERROR", 0, 0)], [("SKIPPED", 0, 0)]),
    ("sequence-with-memory-yield", '<SequenceWithMemory><Script code="a += 1"/><Script code="b += 1"/>'
     '</SequenceWithMemory>', [("RUNNING", 1, 0), ("SUCCESS", 1, 1)], [("SUCCESS", 1, 1), ("SUCCESS", 2, 2)]),
    ("stale-condition-child", '<Fallback><IfThenElse _onSuccess="b := 1"><AlwaysFailure _successIf="a == 1"/>'
     '<AlwaysSuccess/></IfThenElse><Script code="a := 1"/></Fallback>',
     [("SUCCESS", 1, 0), ("SUCCESS", 1, 0)], [("SUCCESS", 1, 0), ("SUCCESS", 1, 1)]),
    ("arith-right-assoc", '<Script code="a := 10 - 2 - 3; b := 8 / 2 / 2"/>', [("SUCCESS", 11, 8)],
     [("SUCCESS", 5, 2)]),
    ("setblackboard-literal", '<Sequence><Script code="x := 0"/><SetBlackboard value="5" output_key="x"/>'
     '<Script code="a := x"/></Sequence>', [("ERROR", 0, 0)], [("SUCCESS", 5, 0)]),
]


def _observed(trace: Trace, n: int) -> list:
    return [(t.status, *(None if e is None else int(e) for e in t.entries[:2])) for t in trace.ticks[:n]]


@needs_btcpp
@pytest.mark.parametrize("key, body, bt_expected, ld_expected", DOCUMENTED_CASES, ids=[c[0] for c in DOCUMENTED_CASES])
def test_each_documented_difference(key, body, bt_expected, ld_expected):
    """The example of each difference docs/bt_mapping.md lists: BT.CPP does what the doc says it
    does, LabDrone what the doc says it does instead."""
    xml = _doc(body)
    assert _observed(btcpp_trace(xml, btpy), len(bt_expected)) == bt_expected
    assert _observed(labdrone_trace(xml)[0], len(ld_expected)) == ld_expected


@needs_btcpp
def test_unreachable_parallel_threshold_is_refused_at_load():
    """success_count larger than the children: LabDrone refuses the tree when it is built, BT.CPP
    throws when the Parallel is ticked (`parallel-threshold-at-load`)."""
    xml = _doc('<Parallel success_count="3"><AlwaysSuccess/><AlwaysSuccess/></Parallel>')
    assert btcpp_trace(xml, btpy).ticks[0].status == "ERROR"
    assert "can never be met by 2 children" in labdrone_trace(xml)[0].load_error


@needs_btcpp
@pytest.mark.parametrize("code", [".5", "+a", "a := 1;", "!a + 1", "1 + 2 .. 'x'", "a and b", "1.",
                                  "9223372036854775808"])
def test_scripts_btcpp_refuses_are_refused_at_load(code):
    """Scripts BT.CPP refuses when it loads the tree are refused by LabDrone too."""
    xml = _doc(f'<Script code="{_attr(code)}"/>')
    assert btcpp_trace(xml, btpy).load_error and labdrone_trace(xml)[0].load_error
