"""The lab's access rule on the web page (thesis §1.4.4): one student in control, first come first
served, the others watch and see their place in the queue.

`AccessControl` holds the page connections (one per WebSocket) and the queue of students. A
connection starts as an anonymous watcher; ``identify`` with a verified token (`tokens.Principal`)
makes a student join the end of the queue (a student with two tabs holds one place), a teacher
watch. The head of the queue is in control. Control is handed on when

- the controller leaves (its last connection closed),
- its token expires (it then watches anonymously), or
- it has held control for ``control_timeout_s`` while another student waits (counted from when
  the first one started waiting; it then goes to the end of the queue: first come, first served,
  again).

`AccessControl.may_command` is the one rule for commands: the controller may send every command;
the emergency land is also allowed to a teacher's token, always; anybody else is refused with a
message saying why and where they stand. Times come from the callables passed in (monotonic for
the holds, UNIX time for the token expiries), never read here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .tokens import Principal

__all__ = ["EMERGENCY_LAND", "AccessFull", "AccessView", "AccessControl"]

EMERGENCY_LAND = "emergency_land"


class AccessFull(RuntimeError):
    """No room for another page connection (``max_watchers``)."""


@dataclass(frozen=True)
class AccessView:
    """What one connection is told about its access.

    Attributes
    ----------
    role : str
        ``"controller"``, ``"waiting"`` (a student in the queue), ``"teacher"`` or ``"watcher"``
        (no valid token).
    student_id : str or None
        Whom the token names.
    place : int or None
        1-based place among the waiting students (None unless ``role == "waiting"``).
    queue_length : int
        Students queued behind the controller.
    controlled : bool
        Whether some student is in control.
    message : str
        One sentence for the page.
    """

    role: str
    student_id: str | None
    place: int | None
    queue_length: int
    controlled: bool
    message: str

    def as_dict(self) -> dict:
        return {"role": self.role, "student": self.student_id, "place": self.place,
                "queue_length": self.queue_length, "controlled": self.controlled, "message": self.message}


class AccessControl:
    """Connections, the students' queue and the control hand-over (see the module docstring).

    Parameters
    ----------
    control_timeout_s : float
        Longest hold (s) while another student waits.
    max_connections : int
        Connections served at once.
    monotonic : callable () -> float
        Seconds, for the holds.
    unix_time : callable () -> float
        UNIX seconds, for the token expiries.
    """

    def __init__(self, *, control_timeout_s: float, max_connections: int,
                 monotonic: Callable[[], float], unix_time: Callable[[], float]) -> None:
        if not control_timeout_s > 0:
            raise ValueError(f"AccessControl.control_timeout_s: expected > 0 s; got {control_timeout_s!r}")
        if max_connections < 1:
            raise ValueError(f"AccessControl.max_connections: expected >= 1; got {max_connections!r}")
        self.control_timeout_s = float(control_timeout_s)
        self.max_connections = int(max_connections)
        self._monotonic = monotonic
        self._unix_time = unix_time
        self._next_id = 1
        self._principals: dict[int, Principal | None] = {}  # connection -> who (None: anonymous)
        self._queue: list[str] = []  # student ids, head in control
        self._since: float | None = None  # since when the head's hold counts (monotonic s)
        self._notes: dict[int, str] = {}  # connection -> the last thing that happened to it

    # ------------------------------------------------------------------ connections
    def connect(self) -> int:
        """A new connection, watching anonymously; `AccessFull` when there is no room."""
        if len(self._principals) >= self.max_connections:
            raise AccessFull(f"the page serves at most {self.max_connections} viewers at once; try again later")
        conn = self._next_id
        self._next_id += 1
        self._principals[conn] = None
        return conn

    def identify(self, conn: int, principal: Principal) -> None:
        """``conn`` shows a verified token: a student joins the queue (once per student id)."""
        if conn not in self._principals:
            raise KeyError(f"AccessControl.identify: no connection {conn}")
        self._principals[conn] = principal
        if not principal.teacher and principal.student_id not in self._queue:
            self._queue.append(principal.student_id)
            if len(self._queue) <= 2:  # the head's hold counts from when someone first waits for it
                self._since = self._monotonic()

    def leave(self, conn: int) -> None:
        """``conn`` closed; its student leaves the queue with its last connection."""
        principal = self._principals.pop(conn, None)
        self._notes.pop(conn, None)
        if principal is not None and not principal.teacher and principal.student_id in self._queue:
            if not any(p is not None and p.student_id == principal.student_id and not p.teacher
                       for p in self._principals.values()):
                self._drop(principal.student_id)

    def _drop(self, student_id: str) -> None:
        was_head = bool(self._queue) and self._queue[0] == student_id
        self._queue.remove(student_id)
        if was_head:
            self._since = self._monotonic() if self._queue else None

    def update(self) -> bool:
        """Apply expiries and the control timeout; True when the queue changed."""
        changed = False
        now_unix = self._unix_time()
        for conn, p in list(self._principals.items()):
            if p is not None and now_unix >= p.expires_unix:
                self._principals[conn] = None
                self._notes[conn] = "your session token expired: you now watch (ask the lab server for a new one)"
                if not p.teacher and p.student_id in self._queue and not any(
                        q is not None and q.student_id == p.student_id and not q.teacher
                        for q in self._principals.values()):
                    self._drop(p.student_id)
                changed = True
        if len(self._queue) > 1 and self._since is not None \
                and self._monotonic() - self._since >= self.control_timeout_s:
            head = self._queue.pop(0)
            self._queue.append(head)
            self._since = self._monotonic()
            for conn, p in self._principals.items():
                if p is not None and p.student_id == head and not p.teacher:
                    self._notes[conn] = (f"your {self.control_timeout_s:.0f} s in control are over while others "
                                         "waited: you are back in the queue")
            changed = True
        return changed

    # ------------------------------------------------------------------ questions
    @property
    def connections(self) -> list[int]:
        return list(self._principals)

    @property
    def controller(self) -> str | None:
        """The student id in control, or None."""
        return self._queue[0] if self._queue else None

    def principal(self, conn: int) -> Principal | None:
        return self._principals.get(conn)

    def view(self, conn: int) -> AccessView:
        """What ``conn`` is told (role, place, message)."""
        p = self._principals.get(conn)
        waiting = len(self._queue) - 1 if self._queue else 0
        controlled = bool(self._queue)
        note = self._notes.get(conn, "")
        if p is None:
            msg = "You watch without a session token: the lab server's link (#token=...) lets you queue for control."
            return AccessView("watcher", None, None, waiting, controlled, " ".join(x for x in (note, msg) if x))
        if p.teacher:
            return AccessView("teacher", p.student_id, None, waiting, controlled,
                              "Teacher: you watch; the emergency land is always yours.")
        i = self._queue.index(p.student_id)
        if i == 0:
            msg = "You are in control of the drone."
            if waiting:
                msg += f" {waiting} student{'s' if waiting > 1 else ''} waiting."
            return AccessView("controller", p.student_id, None, waiting, True, " ".join(x for x in (note, msg) if x))
        msg = f"Another student controls the drone; you watch, place {i} in the queue."
        return AccessView("waiting", p.student_id, i, waiting, True, " ".join(x for x in (note, msg) if x))

    def may_command(self, principal: Principal | None, kind: str) -> tuple[bool, str]:
        """Whether ``principal`` (None: no valid token) may send ``kind`` now, and why not."""
        if principal is None:
            return False, "refused: no valid session token; you can only watch"
        if principal.teacher:
            if kind == EMERGENCY_LAND:
                return True, ""
            return False, "refused: a teacher's token allows the emergency land only"
        if principal.student_id == self.controller:
            return True, ""
        if principal.student_id in self._queue:
            i = self._queue.index(principal.student_id)
            return False, (f"refused: another student controls the drone; you watch, place {i} in the queue")
        return False, "refused: you are not in the queue (open the page with your token to queue for control)"
