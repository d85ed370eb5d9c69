"""Property: mutated and random XML given to the loader and validator yields a tree or a TreeError."""

import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from py_trees.common import Status

from labdrone.behaviours.navdata import NavdataCache
from labdrone.behaviours.registry import MissionServices, drone_registry
from labdrone.bt.builder import build_tree
from labdrone.bt.errors import TreeError
from labdrone.bt.registry import NodeRegistry
from labdrone.bt.xmldoc import load_document, parse_xml
from labdrone.drone.stub import StubDrone
from labdrone.executive.clock import SimClock
from labdrone.executive.validate_command import validate_file

DATA = os.path.join(os.path.dirname(__file__), "data")
DEMO = os.path.join(os.path.dirname(__file__), "..", "..", "labdrone", "trees", "demo.xml")
SEEDS = [open(p, encoding="utf-8").read() for p in (
    DEMO, os.path.join(DATA, "nav2_replanning.xml"), os.path.join(DATA, "btcpp_crossdoor.xml"))]
TAGS = ["Sequence", "Fallback", "ReactiveSequence", "Parallel", "IfThenElse", "WhileDoElse", "Inverter",
        "Repeat", "RetryUntilSuccessful", "Timeout", "Delay", "RunOnce", "SubTree", "Script", "SetBlackboard",
        "Sleep", "TakeOff", "Hover", "BatteryAbove", "Unknown", "Action", "BehaviorTree", "include"]
ATTRS = ["ID", "name", "num_cycles", "msec", "code", "threshold", "_skipIf", "_while", "_autoremap",
         "success_count", "value", "output_key", "duration", "path"]
VALUES = ["-1", "0", "3", "2.5", "{x}", "{@y}", "{=}", "true", "x := 1", "a &amp;&amp; b", "", "{", "1e999",
          "T", "Sub", "nonexistent.xml", "a + ", "&lt;"]


def check(text: str, tmp_path) -> None:
    """Load, build every tree (both --stub-unknown settings) and run the CLI validator on ``text``."""
    path = tmp_path / "t.xml"
    path.write_text(text, encoding="utf-8", errors="replace")
    try:
        doc = load_document(path)
        for tree_id in sorted(doc.trees):
            for stub in (False, True):
                try:
                    build_tree(doc, registry=REGISTRY, services=SERVICES_FACTORY(), tree_id=tree_id, stub_unknown=stub)
                except TreeError:
                    pass
    except TreeError:
        pass
    for stub in (False, True):
        try:
            validate_file(str(path), registry=REGISTRY, tree_id=None, stub_unknown=stub)
        except TreeError:
            pass


def _services():
    return MissionServices(drone=StubDrone(), clock=SimClock(), navdata=NavdataCache())


REGISTRY = drone_registry()
SERVICES_FACTORY = _services


class _SharedSession:
    """One session of the default drone for every validate_file call of this module (closed once)."""

    def __init__(self, session):
        self.services = session.services

    def close(self):
        pass


@pytest.fixture(scope="module", autouse=True)
def one_validator_session():
    """validate_file opens the default drone's session for each tree it builds — a simulator, ~0.2 s
    each, which was 95 % of these fuzzers' time; building only reads the services, so they share one."""
    from labdrone.executive import validate_command

    session = validate_command.open_session(validate_command.DEFAULT_DRONE)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(validate_command, "open_session", lambda *a, **kw: _SharedSession(session))
        yield
    session.close()


@st.composite
def random_element(draw, depth=0):
    tag = draw(st.sampled_from(TAGS))
    attrs = draw(st.dictionaries(st.sampled_from(ATTRS), st.sampled_from(VALUES), max_size=3))
    attr_text = "".join(f' {k}="{v}"' for k, v in attrs.items())
    n = draw(st.integers(0, 3 if depth < 3 else 0))
    kids = "".join(draw(random_element(depth + 1)) for _ in range(n))
    return f"<{tag}{attr_text}>{kids}</{tag}>"


@st.composite
def random_document(draw):
    trees = draw(st.lists(st.tuples(st.sampled_from(["T", "Sub", "A"]), random_element()), min_size=1, max_size=3))
    main = draw(st.sampled_from(["", ' main_tree_to_execute="T"', ' main_tree_to_execute="Q"']))
    body = "".join(f'<BehaviorTree ID="{tid}">{el}</BehaviorTree>' for tid, el in trees)
    return f'<root BTCPP_format="4"{main}>{body}</root>'


@st.composite
def mutated_seed(draw):
    text = draw(st.sampled_from(SEEDS))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["delete", "insert", "replace", "swap_word"]))
        i = draw(st.integers(0, len(text) - 1))
        j = min(len(text), i + draw(st.integers(1, 40)))
        if op == "delete":
            text = text[:i] + text[j:]
        elif op == "insert":
            text = text[:i] + draw(st.sampled_from(["<", ">", "/", '"', "{", "}", "&", "<Sequence>", "</Sequence>",
                                                   ' msec="-5"', ' _while="(("', "\x00", "é"])) + text[i:]
        elif op == "replace":
            text = text[:i] + draw(st.text(max_size=10)) + text[j:]
        else:
            text = text.replace(draw(st.sampled_from(["Sequence", "ID", "msec", "Timeout", "SubTree"])),
                                draw(st.sampled_from(TAGS + ATTRS)), 1)
    return text


# Default profile sized for a loaded 2-core machine (the whole tests/executive well under 20 s):
# checking a document costs ~7 ms, generating a nested random document several times that, so the
# cheap byte-level mutations of real files (the generator that found the real bugs) get the most.
_PROFILE = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
RANDOM_DOCS = settings(max_examples=50, **_PROFILE)
MUTATIONS = settings(max_examples=200, **_PROFILE)


@RANDOM_DOCS
@given(random_document())
def test_random_documents_give_tree_or_tree_error(tmp_path, text):
    """Random well-formed documents of our vocabulary never raise anything but TreeError."""
    check(text, tmp_path)


@MUTATIONS
@given(mutated_seed())
def test_mutated_files_give_tree_or_tree_error(tmp_path, text):
    """Byte-level mutations of real tree files never raise anything but TreeError."""
    check(text, tmp_path)


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=200))
def test_arbitrary_bytes_give_element_or_tree_error(data):
    """The XML reader turns any bytes into an element tree or a TreeError."""
    try:
        parse_xml(data, file="fuzz.xml")
    except TreeError:
        pass


CONTROLS = ["Sequence", "SequenceWithMemory", "ReactiveSequence", "Fallback", "ReactiveFallback",
            "Parallel", "ParallelAll"]
DECORATORS = ['Inverter', 'ForceSuccess', 'ForceFailure', 'KeepRunningUntilFailure', 'Repeat num_cycles="2"',
              'RetryUntilSuccessful num_attempts="2"', 'Timeout msec="200"', 'Delay delay_msec="100"',
              'RunOnce', 'Precondition if="n &lt; 3"']
LEAVES = ['AlwaysSuccess', 'AlwaysFailure', 'Sleep msec="150"', 'Script code="n := n + 1"',
          'ScriptCondition code="n &gt; 2"', 'TakeOff timeout="1"', 'Land timeout="1"',
          'Hover duration="0.2"', 'BatteryAbove', 'NavdataAlive', 'IsFlying',
          'AlwaysSuccess _skipIf="n &gt; 4"', 'AlwaysFailure _while="n &lt; 6" _onFailure="n += 2"']


@st.composite
def valid_element(draw, depth=0):
    kind = draw(st.sampled_from(["leaf"] * 3 + (["control", "decorator"] if depth < 4 else [])))
    if kind == "leaf":
        return f"<{draw(st.sampled_from(LEAVES))}/>"
    if kind == "decorator":
        head = draw(st.sampled_from(DECORATORS))
        return f"<{head}>{draw(valid_element(depth + 1))}</{head.split()[0]}>"
    tag = draw(st.sampled_from(CONTROLS))
    kids = "".join(draw(valid_element(depth + 1)) for _ in range(draw(st.integers(1, 3))))
    return f"<{tag}>{kids}</{tag}>"


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(valid_element())
def test_valid_random_trees_build_and_tick_without_exceptions(tmp_path, body):
    """Trees made only of valid nodes always build and tick 40 times against the stub with no exception."""
    path = tmp_path / "v.xml"
    path.write_text(f'<root BTCPP_format="4"><BehaviorTree ID="T"><Sequence><Script code="n := 0"/>{body}'
                    '</Sequence></BehaviorTree></root>')
    services = _services()
    tree = build_tree(load_document(path), registry=REGISTRY, services=services)
    for k in range(40):
        t = (k + 1) / 30
        services.clock.advance_to(t)
        services.drone.step_to(t)
        services.navdata.drain(services.drone, t)
        tree.root.tick_once()
        assert tree.root.status in (Status.SUCCESS, Status.FAILURE, Status.RUNNING)
