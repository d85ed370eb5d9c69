"""SKIPPED as BehaviorTree.CPP 4 has it: the regressions of issue 17 and the propagation rules,
each expected value observed with BehaviorTree.CPP 4 (behaviortreepy)."""

import pytest
from py_trees.common import Status

from labdrone.bt.blackboard import Blackboard
from labdrone.bt.builder import build_tree
from labdrone.bt.skipping import SKIPPED, outcome
from labdrone.bt.xmldoc import load_document

S, F, R = Status.SUCCESS, Status.FAILURE, Status.RUNNING


def build(tmp_path, body):
    path = tmp_path / "t.xml"
    path.write_text(f'<root BTCPP_format="4"><BehaviorTree ID="T">{body}</BehaviorTree></root>')
    bb = Blackboard()
    bb.set("a", 0)
    return build_tree(load_document(path), blackboard=bb)


def ticks(tree, n=1):
    out = []
    for _ in range(n):
        tree.root.tick_once()
        out.append(outcome(tree.root))
    return out


@pytest.mark.parametrize("body, expected", [
    ('<AlwaysFailure _failureIf="true" _onFailure="a := 5"/>', (F, 5)),
    ('<AlwaysFailure _successIf="true" _onSuccess="a := 5"/>', (S, 5)),
    ('<AlwaysSuccess _failureIf="true" _post="a := 5"/>', (F, 5)),
    ('<AlwaysSuccess _successIf="true" _post="a := 5"/>', (S, 5)),
])
def test_post_conditions_run_when_a_pre_condition_decides(tmp_path, body, expected):
    """_onFailure/_onSuccess/_post run after _failureIf/_successIf decided the node (issue 17)."""
    tree = build(tmp_path, body)
    assert (ticks(tree)[0], tree.blackboard.get("a")) == expected


@pytest.mark.parametrize("body", [
    '<Inverter><AlwaysSuccess _skipIf="true"/></Inverter>',
    '<ForceSuccess><AlwaysFailure _skipIf="true"/></ForceSuccess>',
    '<ForceFailure><AlwaysSuccess _skipIf="true"/></ForceFailure>',
    '<Repeat num_cycles="3"><AlwaysSuccess _skipIf="true"/></Repeat>',
    '<RetryUntilSuccessful num_attempts="3"><AlwaysFailure _skipIf="true"/></RetryUntilSuccessful>',
    '<Fallback><AlwaysFailure _skipIf="true"/><AlwaysSuccess _while="false"/></Fallback>',
    '<Sequence><AlwaysSuccess _skipIf="true"/></Sequence>',
    '<ReactiveFallback><AlwaysFailure _skipIf="true"/></ReactiveFallback>',
    '<Parallel success_count="1"><AlwaysFailure _skipIf="true"/><AlwaysSuccess _skipIf="true"/></Parallel>',
    '<AlwaysSuccess _skipIf="true"/>',
])
def test_decorators_and_controls_pass_skipped_up(tmp_path, body):
    """A decorator passes SKIPPED up, a control whose children were all skipped is skipped, and a
    skipped root reports SKIPPED every tick (issue 17: Inverter over a skipped node was FAILURE)."""
    assert ticks(build(tmp_path, body), 2) == [SKIPPED, SKIPPED]


def test_parallel_counts_skipped_children_as_successes_when_all_are_needed(tmp_path):
    """Parallel with success_count=-1 (all) counts this tick's skipped children as successes."""
    tree = build(tmp_path, '<Parallel><AlwaysFailure _skipIf="true"/><AlwaysSuccess _skipIf="true"/></Parallel>')
    assert ticks(tree) == [S]


def test_skipped_child_under_force_success_in_a_fallback_is_passed_over(tmp_path):
    """<Fallback><ForceSuccess><X _skipIf/></ForceSuccess><AlwaysFailure/></Fallback> ticks the
    AlwaysFailure and fails (issue 17: it succeeded)."""
    tree = build(tmp_path, '<Fallback><ForceSuccess><AlwaysFailure _skipIf="true"/></ForceSuccess>'
                           '<AlwaysFailure/></Fallback>')
    assert ticks(tree) == [F]


def test_fallback_of_skipped_children_lets_its_parent_carry_on(tmp_path):
    """A Fallback whose children are all skipped is skipped, so its Sequence goes on (issue 17)."""
    tree = build(tmp_path, '<Sequence><Fallback><AlwaysFailure _skipIf="true"/></Fallback>'
                           '<Script code="a := 7"/></Sequence>')
    assert ticks(tree) == [S] and tree.blackboard.get("a") == 7


def test_precondition_skipped_runs_no_post_condition(tmp_path):
    """<Precondition if="false" else="SKIPPED" _onSuccess=...> is skipped and runs neither
    _onSuccess nor _post (issue 17)."""
    tree = build(tmp_path, '<Sequence><Precondition if="false" else="SKIPPED" _onSuccess="a := 1" _post="a := 2">'
                           '<AlwaysSuccess/></Precondition><AlwaysSuccess/></Sequence>')
    assert ticks(tree) == [S] and tree.blackboard.get("a") == 0


def test_skipped_node_runs_no_post_condition_and_keep_running_answers_running(tmp_path):
    """A skipped node runs no _post; KeepRunningUntilFailure over a skipped child is RUNNING."""
    tree = build(tmp_path, '<Sequence><AlwaysSuccess _skipIf="true" _post="a := 1"/><AlwaysSuccess/></Sequence>')
    assert ticks(tree) == [S] and tree.blackboard.get("a") == 0
    tree = build(tmp_path, '<KeepRunningUntilFailure><AlwaysSuccess _skipIf="true"/></KeepRunningUntilFailure>')
    assert ticks(tree, 2) == [R, R]


def test_while_false_halts_a_running_node_and_skips_it(tmp_path):
    """_while turning false halts the running node (its _onHalted runs) and skips it."""
    tree = build(tmp_path, '<Sequence><Script code="b := 1"/><KeepRunningUntilFailure _while="a == 0" '
                           '_onHalted="b := 2"><AlwaysSuccess/></KeepRunningUntilFailure></Sequence>')
    assert ticks(tree) == [R]
    tree.blackboard.set("a", 1)
    assert ticks(tree) == [S] and tree.blackboard.get("b") == 2


def test_skipped_condition_of_if_then_else_skips_it(tmp_path):
    """IfThenElse/WhileDoElse with a skipped condition child are skipped (BT.CPP throws: a
    documented difference, `skipped-condition-child`)."""
    for tag in ("IfThenElse", "WhileDoElse"):
        tree = build(tmp_path, f'<{tag}><AlwaysSuccess _skipIf="true"/><Script code="a := 1"/></{tag}>')
        assert ticks(tree) == [SKIPPED] and tree.blackboard.get("a") == 0
