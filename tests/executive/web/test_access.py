"""The access rule (thesis §1.4.4): one controller, first come first served, hand-over."""

from __future__ import annotations

import pytest

from labdrone.executive.web.access import EMERGENCY_LAND, AccessControl, AccessFull
from labdrone.executive.web.tokens import Principal


class Clocks:
    def __init__(self) -> None:
        self.mono = 0.0
        self.unix = 1000.0


def make(clocks: Clocks, *, timeout_s: float = 60.0, max_connections: int = 10) -> AccessControl:
    return AccessControl(control_timeout_s=timeout_s, max_connections=max_connections,
                         monotonic=lambda: clocks.mono, unix_time=lambda: clocks.unix)


def student(name: str, expires: float = 10_000.0) -> Principal:
    return Principal(name, "student", int(expires))


def test_first_come_first_served_with_places_and_handover_on_leave():
    """The first student controls; the others wait in arrival order; leaving hands control on."""
    c = Clocks()
    a = make(c)
    conns = {n: a.connect() for n in ("alice", "bob", "carol")}
    for n in ("alice", "bob", "carol"):
        a.identify(conns[n], student(n))
    assert a.controller == "alice"
    assert [a.view(conns[n]).role for n in ("alice", "bob", "carol")] == ["controller", "waiting", "waiting"]
    assert (a.view(conns["bob"]).place, a.view(conns["carol"]).place) == (1, 2)
    assert "place 2 in the queue" in a.view(conns["carol"]).message
    ok, why = a.may_command(student("bob"), "start")
    assert not ok and "another student controls the drone" in why and "place 1" in why
    a.leave(conns["alice"])
    assert a.controller == "bob" and a.view(conns["carol"]).place == 1
    assert a.may_command(student("bob"), "go_home") == (True, "")


def test_a_student_with_two_tabs_holds_one_place_until_the_last_closes():
    """Two connections of one student are one place; control stays until both are closed."""
    c = Clocks()
    a = make(c)
    t1, t2, other = a.connect(), a.connect(), a.connect()
    a.identify(t1, student("alice"))
    a.identify(t2, student("alice"))
    a.identify(other, student("bob"))
    assert a.view(other).place == 1
    a.leave(t1)
    assert a.controller == "alice"
    a.leave(t2)
    assert a.controller == "bob"


def test_control_timeout_rotates_only_while_someone_waits():
    """After control_timeout_s the controller goes to the end of the queue, if another student waits."""
    c = Clocks()
    a = make(c, timeout_s=60.0)
    ca = a.connect()
    a.identify(ca, student("alice"))
    c.mono = 500.0
    assert not a.update() and a.controller == "alice"  # nobody waits: keep it
    cb = a.connect()
    a.identify(cb, student("bob"))
    c.mono = 559.0
    assert not a.update()
    c.mono = 561.0  # alice has held control since t=0, bob waited
    assert a.update() and a.controller == "bob"
    assert a.view(ca).place == 1 and "back in the queue" in a.view(ca).message
    c.mono = 600.0
    assert not a.update()  # bob's hold started at 561


def test_expired_token_loses_control_and_watches():
    """A controller whose token expires watches anonymously; the next student takes control."""
    c = Clocks()
    a = make(c)
    ca, cb = a.connect(), a.connect()
    a.identify(ca, student("alice", expires=1100))
    a.identify(cb, student("bob"))
    c.unix = 1100.0
    assert a.update()
    assert a.controller == "bob" and a.view(ca).role == "watcher" and "expired" in a.view(ca).message


def test_teacher_may_always_emergency_land_and_nothing_else_watchers_nothing():
    """The teacher's token: emergency land always; other commands refused; no token: refused."""
    c = Clocks()
    a = make(c)
    ct = a.connect()
    teacher = Principal("ms-x", "teacher", 10_000)
    a.identify(ct, teacher)
    ca = a.connect()
    a.identify(ca, student("alice"))
    assert a.controller == "alice" and a.view(ct).role == "teacher"
    assert a.may_command(teacher, EMERGENCY_LAND) == (True, "")
    assert not a.may_command(teacher, "start")[0]
    ok, why = a.may_command(None, EMERGENCY_LAND)
    assert not ok and "no valid session token" in why
    assert a.may_command(student("alice"), EMERGENCY_LAND) == (True, "")


def test_connections_beyond_the_limit_are_refused():
    """max_connections connections are served; the next one is refused with a message."""
    a = make(Clocks(), max_connections=3)
    for _ in range(3):
        a.connect()
    with pytest.raises(AccessFull, match="at most 3 viewers"):
        a.connect()
