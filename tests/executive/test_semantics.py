"""Control nodes, decorators, SubTree scopes and conditions tick as BehaviorTree.CPP v4 does
(or as docs/bt_mapping.md says they differ)."""

import pytest
from py_trees.common import Status

from labdrone.bt.errors import TreeError
from labdrone.bt.skipping import is_skipped

S, F, R, I = Status.SUCCESS, Status.FAILURE, Status.RUNNING, Status.INVALID


def test_sequence_resumes_running_child_and_restarts_after_failure(build, helpers):
    """Sequence: a RUNNING child is resumed without re-ticking earlier ones; FAILURE restarts."""
    t = build('<Sequence><Scripted name="a" plan="S"/><Scripted name="b" plan="RF"/></Sequence>')
    a, b = helpers.find(t, "a"), helpers.find(t, "b")
    assert helpers.tick(t) == R and a.ticks == 1
    assert helpers.tick(t) == F and a.ticks == 1 and b.ticks == 2
    assert helpers.tick(t) == R and a.ticks == 2


def test_sequence_with_memory_resumes_at_failed_child(build, helpers):
    """SequenceWithMemory: after a FAILURE the next tick starts at the failed child."""
    t = build('<SequenceWithMemory><Scripted name="a" plan="S"/><Scripted name="b" plan="F"/>'
              '</SequenceWithMemory>')
    a, b = helpers.find(t, "a"), helpers.find(t, "b")
    assert helpers.tick(t) == F and (a.ticks, b.ticks) == (1, 1)
    assert helpers.tick(t) == F and (a.ticks, b.ticks) == (1, 2)


def test_reactive_sequence_reticks_conditions_and_halts_later_children(build, helpers):
    """ReactiveSequence: every tick starts at the first child; its failure halts the running one."""
    t = build('<ReactiveSequence><Scripted name="c" plan="SSF"/><Scripted name="act" plan="R"/></ReactiveSequence>')
    c, act = helpers.find(t, "c"), helpers.find(t, "act")
    assert helpers.tick(t, 2) == R and c.ticks == 2 and act.ticks == 2
    # c restarts every tick (initialise each time), so its plan stays at "S": force failure by a new plan
    c.plan = "F"
    assert helpers.tick(t) == F and act.halts == 1


def test_fallback_and_reactive_fallback(build, helpers):
    """Fallback resumes at the running child; ReactiveFallback re-ticks the first and halts the rest."""
    t = build('<Fallback><Scripted name="a" plan="F"/><Scripted name="b" plan="RS"/></Fallback>')
    a = helpers.find(t, "a")
    assert helpers.tick(t) == R and helpers.tick(t) == S and a.ticks == 1
    t = build('<ReactiveFallback><Scripted name="a" plan="F"/><Scripted name="b" plan="R"/></ReactiveFallback>')
    a, b = helpers.find(t, "a"), helpers.find(t, "b")
    helpers.tick(t, 2)
    assert a.ticks == 2
    a.plan = "S"
    assert helpers.tick(t) == S and b.halts == 1


def test_parallel_counts(build, helpers):
    """Parallel: success_count successes win, finished children are not re-ticked, failures count."""
    t = build('<Parallel success_count="2" failure_count="2"><Scripted name="a" plan="S"/>'
              '<Scripted name="b" plan="RRS"/><Scripted name="c" plan="R"/></Parallel>')
    a, c = helpers.find(t, "a"), helpers.find(t, "c")
    assert helpers.tick(t, 2) == R and a.ticks == 1
    assert helpers.tick(t) == S and c.halts == 1
    t = build('<Parallel success_count="-1"><Scripted name="a" plan="S"/><Scripted name="b" plan="RF"/></Parallel>')
    assert helpers.tick(t) == R and helpers.tick(t) == F
    with pytest.raises(TreeError, match="can never be met by 2 children"):  # BT.CPP throws when ticked
        build('<Parallel success_count="3"><AlwaysSuccess/><AlwaysSuccess/></Parallel>')
    t = build('<Parallel success_count="{n}"><AlwaysSuccess/><AlwaysSuccess/></Parallel>')
    t.blackboard.set("n", 3)
    assert helpers.tick(t) == F and "can never be met by 2 children" in t.root.feedback_message
    # decided after the first child: BT.CPP does not tick the rest
    t = build('<Parallel success_count="1"><AlwaysSuccess/><Scripted name="late" plan="R"/></Parallel>')
    assert helpers.tick(t) == S and helpers.find(t, "late").ticks == 0
    t = build('<Parallel success_count="-5" failure_count="1"><Scripted name="x" plan="R"/></Parallel>')
    assert helpers.tick(t) == S  # -5 with one child clamps to 0 required successes (BT.CPP max(.., 0))


def test_parallel_all_waits_for_every_child(build, helpers):
    """ParallelAll runs every child to completion, then fails if max_failures were reached."""
    t = build('<ParallelAll max_failures="2"><Scripted name="a" plan="F"/><Scripted name="b" plan="RRS"/>'
              '</ParallelAll>')
    assert helpers.tick(t, 2) == R and helpers.tick(t) == S
    t = build('<ParallelAll><Scripted name="a" plan="F"/><Scripted name="b" plan="RS"/></ParallelAll>')
    assert helpers.tick(t) == R and helpers.tick(t) == F


def test_if_then_else_and_while_do_else(build, helpers):
    """IfThenElse does not re-check its condition while a branch runs; WhileDoElse does, switching branch."""
    t = build('<IfThenElse><Scripted name="c" plan="S"/><Scripted name="then" plan="RRS"/>'
              '<Scripted name="else" plan="S"/></IfThenElse>')
    c = helpers.find(t, "c")
    assert helpers.tick(t, 2) == R and c.ticks == 1 and helpers.tick(t) == S
    t = build('<IfThenElse><AlwaysFailure/><AlwaysSuccess/></IfThenElse>')
    assert helpers.tick(t) == F
    t = build('<WhileDoElse><Scripted name="c" plan="S"/><Scripted name="do" plan="R"/>'
              '<Scripted name="else" plan="R"/></WhileDoElse>')
    c, do, other = helpers.find(t, "c"), helpers.find(t, "do"), helpers.find(t, "else")
    assert helpers.tick(t, 2) == R and c.ticks == 2 and do.ticks == 2
    c.plan = "F"
    assert helpers.tick(t) == R and do.halts == 1 and other.ticks == 1


def test_simple_decorators(build, helpers):
    """Inverter, ForceSuccess, ForceFailure, KeepRunningUntilFailure map child statuses as BT.CPP."""
    cases = [("Inverter", "S", F), ("Inverter", "F", S), ("Inverter", "R", R), ("ForceSuccess", "F", S),
             ("ForceSuccess", "R", R), ("ForceFailure", "S", F), ("KeepRunningUntilFailure", "S", R),
             ("KeepRunningUntilFailure", "F", F)]
    for deco, plan, expected in cases:
        t = build(f'<{deco}><Scripted plan="{plan}"/></{deco}>')
        assert helpers.tick(t) == expected, (deco, plan)


def test_repeat_and_retry_count_one_run_per_tick(build, helpers):
    """Repeat needs num_cycles successes, Retry allows num_attempts runs; -1 means forever."""
    t = build('<Repeat num_cycles="3"><Scripted name="x" plan="S"/></Repeat>')
    assert [helpers.tick(t) for _ in range(3)] == [R, R, S] and helpers.find(t, "x").starts == 3
    t = build('<Repeat num_cycles="-1"><AlwaysSuccess/></Repeat>')
    assert all(helpers.tick(t) == R for _ in range(50))
    t = build('<RetryUntilSuccessful num_attempts="2"><Scripted name="x" plan="F"/></RetryUntilSuccessful>')
    assert [helpers.tick(t) for _ in range(2)] == [R, F]
    t = build('<Repeat num_cycles="0"><Scripted name="x" plan="F"/></Repeat>')
    assert helpers.tick(t) == S and helpers.find(t, "x").ticks == 0
    t = build('<RetryUntilSuccessful num_attempts="0"><Scripted name="x" plan="S"/></RetryUntilSuccessful>')
    assert helpers.tick(t) == F and helpers.find(t, "x").ticks == 0
    t = build('<RetryUntilSuccessful num_attempts="{n}"><AlwaysSuccess/></RetryUntilSuccessful>')
    t.blackboard.set("n", "4")
    assert helpers.tick(t) == S


def test_timeout_delay_sleep_use_the_executive_clock(build, helpers, services):
    """Timeout fails and halts its child after msec, Delay waits delay_msec, Sleep msec: all on the SimClock."""
    clock = services.clock  # ticks every 0.125 s (exact in binary): deadlines fall between ticks
    t = build('<Timeout msec="250"><Scripted name="x" plan="R"/></Timeout>')
    assert helpers.tick(t, 2, clock=clock, dt=0.125) == R
    assert helpers.tick(t, 1, clock=clock, dt=0.125) == F and helpers.find(t, "x").halts == 1
    t = build('<Delay delay_msec="300"><Scripted name="x" plan="S"/></Delay>')
    statuses = [helpers.tick(t, clock=clock, dt=0.125) for _ in range(4)]
    assert statuses == [R, R, R, S] and helpers.find(t, "x").ticks == 1
    t = build('<Sleep msec="200"/>')
    assert [helpers.tick(t, clock=clock, dt=0.125) for _ in range(3)] == [R, R, S]


def test_run_once(build, helpers):
    """RunOnce ticks its child to completion once, then is skipped (and so is a Sequence of it
    alone, as in BT.CPP) or repeats the child's status."""
    t = build('<Sequence><RunOnce><Scripted name="x" plan="F"/></RunOnce></Sequence>')
    assert helpers.tick(t) == F and helpers.find(t, "x").ticks == 1
    helpers.tick(t)
    assert is_skipped(t.root) and helpers.find(t, "x").ticks == 1
    t = build('<Sequence><RunOnce><Scripted name="x" plan="F"/></RunOnce><AlwaysSuccess/></Sequence>')
    assert helpers.tick(t) == F and helpers.tick(t) == S and helpers.find(t, "x").ticks == 1
    t = build('<Fallback><RunOnce then_skip="false"><Scripted name="x" plan="F"/></RunOnce>'
              '<AlwaysSuccess/></Fallback>')
    assert helpers.tick(t) == S and helpers.tick(t) == S and helpers.find(t, "x").ticks == 1


def test_subtree_remapping_forms(build, helpers):
    """{key} remaps, literals set constants, {=} keeps the name, {@key} reaches the root, scopes isolate."""
    doc = '''<root BTCPP_format="4" main_tree_to_execute="Main">
      <BehaviorTree ID="Main"><Sequence>
        <Script code="speed := 2; top := 1"/>
        <SubTree ID="Child" v="{speed}" c="7" same="{=}" out="{result}"/>
        <SubTree ID="Child2" _autoremap="true"/>
      </Sequence></BehaviorTree>
      <BehaviorTree ID="Child"><Script code="out := c == 7 ? v * 7 + @top : 0; private := 1; same := 5"/>
      </BehaviorTree>
      <BehaviorTree ID="Child2"><Script code="speed += 10; auto := 1"/></BehaviorTree>
    </root>'''
    t = build(doc)
    assert helpers.tick(t) == S
    root = t.blackboard
    assert root.get("result") == 2 * 7 + 1
    assert root.get("same") == 5
    assert not root.contains("private") and not root.contains("v")
    assert root.get("speed") == 12 and root.get("auto") == 1


def test_pre_and_post_conditions(build, helpers):
    """_skipIf/_successIf/_failureIf gate a start, _while halts, _onSuccess/_onFailure/_post/_onHalted run."""
    t = build('''<Sequence>
        <Script code="go := false; n := 0"/>
        <Scripted name="skipped" plan="F" _skipIf="!go"/>
        <Scripted name="forced" plan="F" _successIf="n == 0" />
        <Scripted name="ok" plan="S" _onSuccess="n += 1" _post="post := n"/>
      </Sequence>''')
    assert helpers.tick(t) == S
    assert helpers.find(t, "skipped").ticks == 0 and helpers.find(t, "forced").ticks == 0
    assert t.blackboard.get("n") == 1 and t.blackboard.get("post") == 1
    t = build('''<Fallback>
        <Scripted name="skipped" plan="S" _skipIf="true"/>
        <Scripted name="failing" plan="F" _onFailure="failed := true"/>
        <AlwaysSuccess _failureIf="1 == 1"/>
        <Scripted name="last" plan="S"/>
      </Fallback>''')
    assert helpers.tick(t) == S and helpers.find(t, "skipped").ticks == 0
    assert t.blackboard.get("failed") is True
    t = build('''<Sequence><Script code="keep := true"/>
        <Scripted name="w" plan="R" _while="keep" _onHalted="halted := true"/></Sequence>''')
    assert helpers.tick(t) == R
    t.blackboard.set("keep", False)
    assert helpers.tick(t) == S and helpers.find(t, "w").halts == 1 and t.blackboard.get("halted") is True


def test_condition_script_runtime_error_is_failure_not_exception(build, helpers):
    """A condition reading a missing entry makes the node FAILURE with the error as feedback."""
    t = build('<AlwaysSuccess _skipIf="undefined_entry > 1"/>')
    assert helpers.tick(t) == F and "has not been written" in t.root.feedback_message


def test_set_blackboard_and_script_condition(build, helpers):
    """SetBlackboard writes strings or copies entries; ScriptCondition reads them converted."""
    t = build('''<Sequence>
        <SetBlackboard value="0.35" output_key="level"/>
        <SetBlackboard value="{level}" output_key="{copy}"/>
        <ScriptCondition code="copy > 0.3 &amp;&amp; level &lt; 0.4"/>
        <UnsetBlackboard key="level"/>
      </Sequence>''')
    assert helpers.tick(t) == S
    assert t.blackboard.get("copy") == "0.35" and not t.blackboard.contains("level")


def test_precondition_checks_only_when_starting(build, helpers):
    """Precondition ticks its child while `if` holds at the start, returns `else` otherwise, and does
    not re-check while the child runs; a bad script is a load error."""
    t = build('''<Sequence><Script code="ok := true"/>
        <Precondition if="ok" else="FAILURE"><Scripted name="x" plan="RRS"/></Precondition></Sequence>''')
    assert helpers.tick(t) == R
    t.blackboard.set("ok", False)
    assert helpers.tick(t) == R and helpers.tick(t) == S  # running child not re-checked
    t = build('<Precondition if="1 > 2" else="SUCCESS"><Scripted name="x" plan="F"/></Precondition>')
    assert helpers.tick(t) == S and helpers.find(t, "x").ticks == 0
    t = build('<Fallback><Precondition if="false" else="SKIPPED"><AlwaysSuccess/></Precondition>'
              '<AlwaysFailure/></Fallback>')
    assert helpers.tick(t) == F
    with pytest.raises(TreeError, match="column"):
        build('<Precondition if="a |"><AlwaysSuccess/></Precondition>')


def test_switch_selects_case_halts_previous_and_defaults(build, helpers):
    """Switch3 ticks the matching case (numbers compared numerically), halts a running case when the
    variable changes, and ticks the default child when nothing matches or the entry is unset."""
    t = build('''<Switch3 variable="{mode}" case_1="takeoff" case_2="42" case_3="land">
        <Scripted name="c1" plan="R"/><Scripted name="c2" plan="S"/><Scripted name="c3" plan="S"/>
        <Scripted name="default" plan="F"/></Switch3>''')
    assert helpers.tick(t) == F and helpers.find(t, "default").ticks == 1  # entry not written yet
    t.blackboard.set("mode", "takeoff")
    assert helpers.tick(t) == R
    t.blackboard.set("mode", 42.0)
    assert helpers.tick(t) == S and helpers.find(t, "c1").halts == 1 and helpers.find(t, "c2").ticks == 1
    t.blackboard.set("mode", "hover")
    assert helpers.tick(t) == F and helpers.find(t, "default").ticks == 2
    with pytest.raises(TreeError, match="exactly 3"):
        build('<Switch2 variable="{m}" case_1="a" case_2="b"><AlwaysSuccess/><AlwaysSuccess/></Switch2>')
