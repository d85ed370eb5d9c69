"""The tree drawing's node ids follow the flight record's pre-order; the status string."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

from py_trees.common import Status

from labdrone.behaviours.registry import drone_registry
from labdrone.bt.builder import load_tree
from labdrone.executive.session import open_session
from labdrone.executive.web.handover import Mailbox
from labdrone.executive.web.tree_view import TreeIndex, status_string, tree_svg

TREE = Path(__file__).resolve().parents[3] / "labdrone" / "trees" / "student_mission.xml"


def test_every_node_has_the_id_of_its_preorder_index_and_its_own_title():
    """Group n<k> is node k of node_paths (its title names that node's XML ID); a viewBox is added."""
    session = open_session("sim")
    try:
        registry = drone_registry()
        tree = load_tree(str(TREE), registry=registry, services=session.services)
    finally:
        session.close()
    index = TreeIndex.of(tree)
    svg = tree_svg(tree, kinds={d.node_id: d.kind for d in registry})
    root = ET.fromstring(svg)
    ns = {"s": "http://www.w3.org/2000/svg"}
    groups = root.findall("s:g", ns)
    assert [g.get("id") for g in groups] == [f"n{k}" for k in range(len(index.nodes))]
    for g, node_id in zip(groups, index.node_ids):
        assert g.find("s:title", ns).text.split()[0] == node_id
    assert re.match(r'<svg [^>]*viewBox="0 0 \d+ \d+"', svg)
    assert index.paths[0] == "/student_mission" and len(set(index.paths)) == len(index.paths)


def test_status_string_one_character_per_node():
    """I, R, S, F for invalid, running, success, failure, in the given order."""
    class N:
        def __init__(self, s):
            self.status = s

    assert status_string([N(Status.INVALID), N(Status.RUNNING), N(Status.SUCCESS), N(Status.FAILURE)]) == "IRSF"


def test_mailbox_drops_the_oldest_and_never_blocks():
    """A full box drops its oldest item (counted); take gives the rest in order."""
    box: Mailbox[int] = Mailbox(size=2)
    for i in range(5):
        box.put(i)
    assert box.take() == [3, 4] and box.dropped == 3 and box.put_count == 5 and box.take() == []
