"""The scoped blackboard: remapping into the parent, autoremap, private keys, the root scope."""

import pytest

from labdrone.bt.blackboard import Blackboard


def test_remap_reads_and_writes_the_parent_entry():
    """A remapped key is the parent's entry under its own name, in both directions."""
    root = Blackboard()
    child = Blackboard(parent=root, remap={"target": "goal"})
    root.set("goal", 1)
    assert child.get("target") == 1
    child.set("target", 2)
    assert root.get("goal") == 2 and not child.snapshot()


def test_remap_chains_through_nested_scopes_and_to_root():
    """Remaps compose across levels; @key and a remap to @key reach the root scope."""
    root = Blackboard()
    mid = Blackboard(parent=root, remap={"m": "r"})
    leaf = Blackboard(parent=mid, remap={"x": "m", "y": "@top"})
    leaf.set("x", "deep")
    leaf.set("y", 5)
    leaf.set("@direct", True)
    assert root.snapshot() == {"r": "deep", "top": 5, "direct": True}
    assert leaf.root is root and mid.root is root


def test_autoremap_skips_private_keys_and_local_literals():
    """With autoremap every key lives in the parent except _private ones and locally set literals."""
    root = Blackboard()
    child = Blackboard(parent=root, autoremap=True)
    child.set_local("speed", "0.5")
    child.set("shared", 1)
    child.set("_scratch", 2)
    assert root.snapshot() == {"shared": 1}
    assert child.snapshot() == {"speed": "0.5", "_scratch": 2}
    assert child.get("speed") == "0.5" and not root.contains("speed")


def test_isolation_missing_keys_and_unset():
    """Without remapping scopes are isolated; missing keys raise KeyError; unset removes the entry."""
    root = Blackboard()
    child = Blackboard(parent=root)
    root.set("a", 1)
    assert not child.contains("a")
    with pytest.raises(KeyError):
        child.get("a")
    remapped = Blackboard(parent=root, remap={"b": "a"})
    remapped.unset("b")
    assert not root.contains("a")
    remapped.unset("b")  # absent: no error


@pytest.mark.parametrize("key", ["", "1x", "a b", "a.b", "@", "{x}", 3])
def test_bad_keys_are_refused(key):
    """Entry names must be identifiers (optionally @name); the message names the key."""
    with pytest.raises(ValueError, match="identifier"):
        Blackboard().set(key, 1)
    with pytest.raises((KeyError, ValueError)):
        Blackboard().get(key) if isinstance(key, str) else Blackboard.check_key(key)


def test_remap_needs_a_parent():
    """A root scope cannot remap."""
    with pytest.raises(ValueError, match="parent"):
        Blackboard(remap={"a": "b"})
