"""Trees written by other BT.CPP v4 users load; the CLI reports errors as file:line with exit 2."""

import json
import os
import shutil
from xml.parsers import expat

import pytest

from labdrone.behaviours.registry import drone_registry
from labdrone.bt.builder import load_tree
from labdrone.bt.errors import TreeError
from labdrone.bt.xmldoc import load_document
from labdrone.executive.cli import main

DATA = os.path.join(os.path.dirname(__file__), "data")
DEMO = os.path.join(os.path.dirname(__file__), "..", "..", "labdrone", "trees", "demo.xml")
FOREIGN = ["nav2_replanning.xml", "groot2_project.xml", "btcpp_crossdoor.xml"]


@pytest.mark.parametrize("name", FOREIGN)
def test_foreign_files_parse(name):
    """Groot2-, Nav2- and BT.CPP-example-style files parse into trees with file/line kept."""
    doc = load_document(os.path.join(DATA, name))
    assert doc.trees and all(t.line > 0 for t in doc.trees.values())


def test_unknown_leaves_reported_with_lines(services):
    """Without --stub-unknown every foreign node is reported at its own line."""
    with pytest.raises(TreeError) as info:
        load_tree(os.path.join(DATA, "nav2_replanning.xml"), services=services, registry=drone_registry())
    unknown = {(e.line, e.message.split("'")[1]) for e in info.value.errors}
    assert (8, "RecoveryNode") in unknown and (9, "PipelineSequence") in unknown
    assert (13, "ComputePathToPose") in unknown and (11, "RateController") in unknown
    assert (29, "Spin") in unknown and len(unknown) == len(info.value.errors) == 17  # 19 elements, 2 of them ours
    lines = [e.line for e in info.value.errors]
    assert lines == sorted(lines)  # reported in file order
    assert "unknown control node 'RecoveryNode'" in info.value.errors[0].message
    assert any("unknown decorator 'RateController'" in e.message for e in info.value.errors)


def test_stub_unknown_keeps_structure(services):
    """--stub-unknown builds placeholders with their children; our own nodes stay real."""
    tree = load_tree(os.path.join(DATA, "nav2_replanning.xml"), services=services, registry=drone_registry(), stub_unknown=True)
    root = tree.root
    assert type(root).__name__ == "PlaceholderControl" and len(root.children) == 2
    rate = root.children[0].children[1]
    assert type(rate).__name__ == "PlaceholderDecorator" and rate.attributes == {"hz": "2.0"}
    fallback = root.children[1]
    assert type(fallback).__name__ == "Selector" and not fallback.memory  # ReactiveFallback is ours
    assert len(tree.placeholders) == 17


def test_groot_project_uses_models_includes_and_subtrees(services, tmp_path):
    """The Groot2 project needs --tree; models give placeholder kinds and check attributes."""
    path = os.path.join(DATA, "groot2_project.xml")
    with pytest.raises(TreeError, match="choose one with --tree"):
        load_tree(path, services=services, stub_unknown=True, registry=drone_registry())
    tree = load_tree(path, services=services, stub_unknown=True, tree_id="MainTree", registry=drone_registry())
    ids = {o.node_id for o in tree.placeholders}
    assert ids == {"IsGripperReady", "DetectPart", "MoveArm", "CloseGripper", "OpenGripper"}
    for wrong, message in (('speed="0.4"', "'sped' is not a port of MoveArm"),
                           ('grasp_force="12.5"', "SubTree 'PickPart' has no port 'grasp_forse'")):
        copy = tmp_path / wrong.split("=")[0]
        shutil.copytree(DATA, copy)  # the include is relative: keep lib/ beside the edited file
        edited = copy / "groot2_project.xml"
        edited.write_text(edited.read_text().replace(
            wrong, wrong.replace("speed", "sped").replace("grasp_force", "grasp_forse")))
        with pytest.raises(TreeError, match=message):
            load_tree(edited, services=services, stub_unknown=True, tree_id="MainTree", registry=drone_registry())


def test_crossdoor_conditions_and_root_reference(services):
    """The BT.CPP-example-style file loads with placeholders and its scripts compiled."""
    tree = load_tree(os.path.join(DATA, "btcpp_crossdoor.xml"), services=services, registry=drone_registry(), stub_unknown=True)
    assert {o.node_id for o in tree.placeholders} == {"IsDoorClosed", "WalkThrough", "SaySomething", "OpenDoor",
                                                      "PickLock", "SmashDoor"}


def test_cli_run_demo_flies_and_records(tmp_path, capsys):
    """`labdrone run trees/demo.xml` exits 0 and the record holds the take-off and landing."""
    assert main(["run", DEMO, "--record", str(tmp_path)]) == 0
    lines = [json.loads(x) for x in (tmp_path / "flight_record.jsonl").read_text().splitlines()]
    changes = [(x["node"], x["new"]) for x in lines if "node" in x]
    assert ("TakeOff", "SUCCESS") in changes and ("Land", "SUCCESS") in changes
    assert lines[0]["event"] == "start" and lines[-1]["event"] == "stop" and lines[-1]["reason"] == "success"
    assert "success: root SUCCESS" in capsys.readouterr().out


def test_cli_max_time_stops_and_lands(capsys):
    """--max-time stops a running mission and the shutdown lands the drone (exit 1)."""
    assert main(["run", DEMO, "--max-time", "3"]) == 1
    out = capsys.readouterr().out
    assert "max_time: root RUNNING (failsafe landing)" in out


@pytest.mark.parametrize("argv", [
    ["validate", "missing.xml"],
    ["run", "missing.xml"],
    ["show", "missing.xml"],
    ["validate", os.path.join(DATA, "nav2_replanning.xml")],
])
def test_cli_errors_exit_2_without_traceback(argv, capsys):
    """Tree problems exit 2 with file:line lines on stderr and no traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and ":" in err.splitlines()[0]


@pytest.mark.filterwarnings("ignore:.*deprecated")  # pydot's parser uses old pyparsing names
def test_cli_validate_stub_unknown_and_show_svg(tmp_path, capsys):
    """validate --stub-unknown passes foreign files; show writes well-formed SVG and dot."""
    assert main(["validate", "--stub-unknown", os.path.join(DATA, "nav2_replanning.xml")]) == 0
    assert "placeholder for unknown node 'Spin'" in capsys.readouterr().out
    svg, dot = tmp_path / "t.svg", tmp_path / "t.dot"
    assert main(["show", DEMO, "--svg", str(svg), "--dot", str(dot)]) == 0
    expat.ParserCreate().Parse(svg.read_bytes(), True)
    assert dot.read_text().startswith("digraph") and "TakeOff" in capsys.readouterr().out
    import pydot  # a py_trees dependency: an independent dot parser

    graph = pydot.graph_from_dot_data(dot.read_text())[0]
    assert len([n for n in graph.get_nodes() if n.get_name()[1:].isdigit()]) == 16  # demo.xml has 16 nodes
    assert len(graph.get_edges()) == 15


def test_groot_model_round_trip(tmp_path):
    """`nodes --groot` writes a TreeNodesModel our own reader reads back with the same ports."""
    out = tmp_path / "model.xml"
    assert main(["nodes", "--groot", str(out)]) == 0
    text = out.read_text().replace("</root>", '<BehaviorTree ID="T"><AlwaysSuccess/></BehaviorTree></root>')
    out.write_text(text)
    doc = load_document(out)
    hover = doc.models["Hover"]
    assert hover.kind == "Action" and [(p.name, p.type_name, p.default) for p in hover.ports] == [
        ("duration", "double", "3")]
    assert doc.models["BatteryAbove"].kind == "Condition" and "Sequence" not in doc.models


def test_cli_imports_only_the_chosen_command(capsys):
    """Subcommands are imported lazily: `validate` does not import `run`'s or `tune`'s modules."""
    import subprocess
    import sys

    code = ("import sys; from labdrone.executive.cli import main; "
            f"rc = main(['validate', {DEMO!r}]); "
            "print(rc, 'labdrone.executive.run_command' in sys.modules, 'labdrone.autopilot.tune_command' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip().splitlines()[-1] == "0 False False"


def test_cli_nodes_lists_ports_and_help_lists_commands(capsys):
    """`nodes` prints each node with typed ports; bare `labdrone` lists the command table and exits 2."""
    assert main(["nodes", "--kind", "Action"]) == 0
    out = capsys.readouterr().out
    assert "TakeOff (Action)  [needs drone, clock, navdata]" in out and "input timeout: duration = 8" in out
    assert "Sequence" not in out
    assert main([]) == 2
    err = capsys.readouterr().err
    assert all(name in err for name in ("run", "validate", "show", "nodes"))


def test_text_tree_drawing(build):
    """`show` draws one node a line with box characters, IDs, names, ports and placeholders."""
    from labdrone.bt.display import text_tree

    tree = build('''<Sequence name="main">
      <Timeout msec="500"><AlwaysSuccess/></Timeout>
      <Fallback><Foreign x="1"/><Hover duration="{d}" _skipIf="true"/></Fallback>
    </Sequence>''', stub_unknown=True)
    assert text_tree(tree, with_location=False).splitlines() == [
        'Sequence "main"',
        "├── Timeout msec=500",
        "│   └── AlwaysSuccess",
        "└── Fallback",
        "    ├── Foreign x=1 [placeholder]",
        '    └── Hover "Hover [_skipIf]"',
        "        └── Hover duration={d}",
    ]
