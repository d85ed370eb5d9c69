"""Loading and building tree files: every error reads file:line: what, at the right line."""

import pytest

from labdrone.behaviours.registry import MissionServices
from labdrone.bt.builder import load_tree
from labdrone.bt.errors import TreeError
from labdrone.bt.xmldoc import load_document


def write(tmp_path, name, text):
    path = tmp_path / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def error_of(fn, *args, **kw) -> TreeError:
    with pytest.raises(TreeError) as info:
        fn(*args, **kw)
    return info.value


def test_syntax_error_reports_its_line(tmp_path):
    """An XML syntax error names the file and the line where expat stopped."""
    p = write(tmp_path, "bad.xml", '<root BTCPP_format="4">\n<BehaviorTree ID="T">\n<Sequence>\n'
                                   '</BehaviorTree>\n</root>\n')
    err = error_of(load_document, p)
    assert err.file == str(p) and err.line == 4 and "XML syntax error" in err.message
    assert str(err).startswith(f"{p}:4: ")


def test_missing_file_and_missing_include(tmp_path):
    """A missing top file and a missing include are TreeErrors naming the file / include line."""
    assert "cannot read" in error_of(load_document, tmp_path / "nope.xml").message
    p = write(tmp_path, "main.xml", '<root BTCPP_format="4">\n  <include path="sub/none.xml"/>\n'
                                    '  <BehaviorTree ID="T"><AlwaysSuccess/></BehaviorTree>\n</root>\n')
    err = error_of(load_document, p)
    assert err.line == 2 and "none.xml" in err.message


def test_include_is_relative_to_including_file_and_cycles_are_found(tmp_path):
    """Includes resolve against the including file; a cycle is reported at the include line."""
    write(tmp_path, "a/b.xml", '<root BTCPP_format="4"><include path="../c.xml"/>'
                               '<BehaviorTree ID="B"><AlwaysSuccess/></BehaviorTree></root>')
    write(tmp_path, "c.xml", '<root BTCPP_format="4"><BehaviorTree ID="C"><AlwaysFailure/></BehaviorTree></root>')
    main = write(tmp_path, "main.xml", '<root BTCPP_format="4" main_tree_to_execute="M">\n<include path="a/b.xml"/>\n'
                                       '<BehaviorTree ID="M"><SubTree ID="C"/></BehaviorTree></root>')
    doc = load_document(main)
    assert set(doc.trees) == {"M", "B", "C"}
    write(tmp_path, "x.xml", '<root BTCPP_format="4">\n\n<include path="y.xml"/></root>')
    write(tmp_path, "y.xml", '<root BTCPP_format="4">\n<include path="x.xml"/></root>')
    err = error_of(load_document, tmp_path / "x.xml")
    assert "include cycle" in err.message and err.line == 2 and err.file.endswith("y.xml")


def test_duplicate_tree_id_names_both_places(tmp_path):
    """A second BehaviorTree with the same ID is an error pointing at the first definition."""
    p = write(tmp_path, "d.xml", '<root BTCPP_format="4">\n<BehaviorTree ID="T"><AlwaysSuccess/></BehaviorTree>\n'
                                 '<BehaviorTree ID="T"><AlwaysFailure/></BehaviorTree>\n</root>')
    err = error_of(load_document, p)
    assert err.line == 3 and f"{p}:2" in err.message


def test_format_and_document_structure(tmp_path):
    """Format 3, a foreign document element, DOCTYPE and a tree with two roots are refused."""
    cases = {
        '<root BTCPP_format="3"><BehaviorTree ID="T"><AlwaysSuccess/></BehaviorTree></root>': "BTCPP_format",
        '<tree/>': "must be <root>",
        '<!DOCTYPE r [<!ENTITY a "b">]><root BTCPP_format="4"/>': "DOCTYPE",
        '<root BTCPP_format="4"><BehaviorTree ID="T"><AlwaysSuccess/><AlwaysSuccess/></BehaviorTree></root>':
            "exactly one child",
        '<root BTCPP_format="4"><Sequence/></root>': "unexpected <Sequence>",
        '<root BTCPP_format="4"><BehaviorTree ID="a b"><AlwaysSuccess/></BehaviorTree></root>': "forbidden",
    }
    for i, (text, fragment) in enumerate(cases.items()):
        err = error_of(load_document, write(tmp_path, f"f{i}.xml", text))
        assert fragment in err.message, (text, err)


def test_unknown_node_lists_closest_names(build):
    """An unknown ID is reported at its line with the closest registered names."""
    err = error_of(build, "<Sequence>\n<TakeOf/>\n</Sequence>")
    assert err.line == 4 and "unknown node 'TakeOf'" in err.message and "TakeOff" in err.message


def test_all_problems_are_collected(build):
    """One pass reports every problem, each with its own line."""
    err = error_of(build, "<Sequence>\n<Foo/>\n<Sleep/>\n<Sleep msec='x'/>\n<Sleep msec='1' rate='2'/>\n</Sequence>")
    lines = [e.line for e in err.errors]
    messages = " | ".join(e.message for e in err.errors)
    assert lines == [4, 5, 6, 7], messages
    assert "required port 'msec'" in messages and "expects an integer number of milliseconds" in messages
    assert "unknown attribute 'rate'" in messages


def test_wrong_types_and_bad_references(build):
    """Literals are converted at build time; malformed references and literal outputs are refused."""
    for body, fragment in [
        ('<BatteryAbove threshold="high"/>', "expects a finite number"),
        ('<BatteryAbove threshold="1.5"/>', "expects a value in [0, 1]"),
        ('<Repeat num_cycles="-2"><AlwaysSuccess/></Repeat>', "expects a value in [-1, inf]"),
        ('<BatteryAbove threshold="{level}"/>', None),  # an entry: its range is checked when read
        ('<Repeat num_cycles="2.5"><AlwaysSuccess/></Repeat>', "expects an integer"),
        ('<RunOnce then_skip="yes"><AlwaysSuccess/></RunOnce>', "true or false"),
        ('<BatteryAbove threshold="{bad key}"/>', "identifier"),
        ('<BatteryAbove threshold="{x"/>', "malformed"),
    ]:
        if fragment is None:
            build(body)
            continue
        assert fragment in error_of(build, body).message, body


def test_child_counts_and_kinds(build):
    """Decorators take one child, leaves none, controls at least one; explicit kinds must match."""
    assert "exactly 1" in error_of(build, "<Inverter/>").message
    assert "at least 1" in error_of(build, "<Sequence/>").message
    assert "2 to 3" in error_of(build, "<IfThenElse><AlwaysSuccess/></IfThenElse>").message
    assert "takes exactly 0" in error_of(build, "<AlwaysSuccess><AlwaysSuccess/></AlwaysSuccess>").message
    assert "registered as an Action" in error_of(build, '<Condition ID="TakeOff"/>').message


def test_missing_service_fails_to_build(tmp_path, registry):
    """A node whose service this run does not provide fails with file:line naming the service."""
    p = write(tmp_path, "s.xml", '<root BTCPP_format="4">\n<BehaviorTree ID="T">\n<TakeOff/>\n</BehaviorTree></root>')
    err = error_of(load_tree, p, registry=registry, services=MissionServices())
    assert err.line == 3 and "needs the service(s) drone, clock, navdata" in err.message


def test_subtree_cycle_and_unknown_subtree(build):
    """A SubTree that includes itself (directly or not) and an unknown SubTree ID are errors."""
    doc = ('<root BTCPP_format="4" main_tree_to_execute="A">\n'
           '<BehaviorTree ID="A"><SubTree ID="B"/></BehaviorTree>\n'
           '<BehaviorTree ID="B">\n<Sequence><SubTree ID="A"/></Sequence></BehaviorTree>\n</root>')
    err = error_of(build, doc)
    assert "SubTree cycle: A -> B -> A" in err.message and err.line == 4
    assert "names no BehaviorTree" in error_of(build, '<SubTree ID="Nope"/>').message
    assert "use <SubTree" not in error_of(build, '<SubTree ID="Nope"/>').message


def test_compact_reference_to_tree_suggests_subtree(build):
    """<X/> where X is a BehaviorTree ID points the author at <SubTree ID="X"/>."""
    doc = ('<root BTCPP_format="4" main_tree_to_execute="A"><BehaviorTree ID="A"><B/></BehaviorTree>'
           '<BehaviorTree ID="B"><AlwaysSuccess/></BehaviorTree></root>')
    assert 'SubTree ID="B"' in error_of(build, doc).message


def test_tree_choice(build):
    """One tree runs; several need main_tree_to_execute or --tree; unknown IDs are listed."""
    two = ('<root BTCPP_format="4"><BehaviorTree ID="A"><AlwaysSuccess/></BehaviorTree>'
           '<BehaviorTree ID="B"><AlwaysFailure/></BehaviorTree></root>')
    assert "choose one with --tree" in error_of(build, two).message
    assert build(two, tree_id="B").tree_id == "B"
    assert "A, B" in error_of(build, two, tree_id="C").message
    assert build("<AlwaysSuccess/>").tree_id == "T"


def test_unsupported_reserved_attribute_and_bad_condition_script(build):
    """Unknown underscore attributes and unparsable condition scripts are errors, not ignored."""
    assert "'_skipIff' is not supported" in error_of(build, '<AlwaysSuccess _skipIff="true"/>').message
    err = error_of(build, '<AlwaysSuccess _skipIf="a &amp; b"/>')
    assert "_skipIf" in err.message and "column 3" in err.message


def test_unknown_encoding_is_a_tree_error(tmp_path):
    """An XML declaration with an unknown encoding is a TreeError (found by the property test)."""
    p = write(tmp_path, "enc.xml", '<?xml version="1.0" encoding="TF-8"?><root BTCPP_format="4"/>')
    assert "unknown encoding" in error_of(load_document, p).message
