"""The value rules of BT.CPP's script language: what each operator accepts and returns, and what
an assignment stores (used by `labdrone.bt.script`; docs/bt_mapping.md, "Script language").

BT.CPP's rules (``scripting/operators.hpp``, checked against the library by
tests/bt/test_differential.py), with LabDrone's few deliberate differences marked:

- values are booleans, integers, doubles and strings. ``true``/``false`` are booleans here
  (integers 1/0 in BT.CPP) and count as 1 and 0 wherever a number is needed;
- ``+ - * /`` and unary ``-`` need numbers and give a double (``1 + 1`` is 2.0); ``+`` of two
  strings concatenates; a string is never read as a number by arithmetic (``'3' + 1`` is an
  error). An integer of magnitude 2**53 or more is refused by arithmetic (BT.CPP: "loss of
  precision"). *LabDrone*: a result that is not finite (``1 / 0``, an overflow) is an error,
  where BT.CPP stores ``inf``/``nan``;
- ``..`` joins a string with a string or a number (integers as ``1``, doubles as ``1.500000``,
  C's ``%f``); two numbers are an error;
- comparisons: two numbers (``==``/``!=`` within float epsilon, 1.19e-7), two strings (as text),
  or a string and a number (the string read as a number, ``'true'``/``'false'`` as 1/0);
  they give a boolean;
- ``&&`` and ``||`` evaluate both sides (no short circuit) and need numbers: an integer must be
  0 or 1, a double is true when non-zero; ``!`` reads any number (non-zero is true); strings
  are refused by all three;
- a condition (``_skipIf``, ``ScriptCondition``, ``Precondition if``...) must give a boolean,
  an integer 0 or 1 or a double (non-zero: true); a string or another integer is an error;
- an assignment to an existing entry keeps the entry's type: an integer entry takes a whole
  number within int64 (``a := 0; a := 1 / 2`` is an error, ``a := 0; a += 2.0`` stores 2), a
  double entry any number, a string entry a string; a string assigned to a number entry is read
  as a number. *LabDrone*: an entry holding a boolean takes any number (BT.CPP's ``true`` is the
  integer 1, so there ``b := true; b := 0.5`` is an error; its comparisons give doubles, so
  ``b := 1 > 0; b := 0.5`` is not).
"""

from __future__ import annotations

import math
import numbers
from typing import Any

__all__ = ["ScriptError", "number", "truth", "condition_truth", "arith", "concat", "compare", "negate",
           "logical_not", "ternary_truth", "assigned", "text", "EXACT", "INT64_MIN", "INT64_MAX"]

EXACT = 2 ** 53  # integers from here on are refused by arithmetic (BT.CPP: "loss of precision")
INT64_MIN, INT64_MAX = -(2 ** 63), 2 ** 63 - 1
_FLOAT_EPS = 1.1920928955078125e-07  # std::numeric_limits<float>::epsilon(), BT.CPP's IsSame


class ScriptError(ValueError):
    """A script that does not parse (``column`` is 1-based), or fails while it runs (``column`` 0)."""

    def __init__(self, message: str, *, column: int = 0):
        self.message = message
        self.column = column
        super().__init__(f"{message} (column {column})" if column else message)


def _is_int(v: Any) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (bool, numbers.Real))


def _finite(x: float, what: str) -> float:
    if not math.isfinite(x):
        raise ScriptError(f"{what}: the result is not a finite number ({x!r})")
    return x


def number(v: Any, what: str) -> float:
    """``v`` as the double arithmetic and comparisons use; ScriptError if it is not a number."""
    if isinstance(v, bool):
        return 1.0 if v else 0.0
    if _is_int(v):
        if abs(v) >= EXACT:
            raise ScriptError(f"{what}: the integer {v} is too large to be exact as a double (|n| < 2**53)")
        return float(v)
    if isinstance(v, numbers.Real):
        x = float(v)
        if not math.isfinite(x):
            raise ScriptError(f"{what}: {x!r} is not a finite number")
        return x
    raise ScriptError(f"{what}: expected a number, got {_describe(v)}")


def _describe(v: Any) -> str:
    if isinstance(v, str):
        return f"the string {v!r}"
    if v is None:
        return "an empty entry"
    return f"{v!r} ({type(v).__name__})"


def _string_number(s: str, what: str) -> float:
    """BT.CPP's ``StringToDouble``: 'true'/'false' are 1/0, else the string must spell a number."""
    if s == "true":
        return 1.0
    if s == "false":
        return 0.0
    try:
        return number(float(s), what)
    except ValueError:
        raise ScriptError(f"{what}: the string {s!r} is not a number") from None


def truth(v: Any, what: str) -> bool:
    """A number as a boolean for ``&&``/``||`` and conditions: an integer must be 0 or 1."""
    if isinstance(v, bool):
        return v
    if _is_int(v):
        if v in (0, 1):
            return v == 1
        raise ScriptError(f"{what}: the integer {v} is not a boolean (only 0 and 1 are)")
    if isinstance(v, numbers.Real):
        return number(v, what) != 0.0
    raise ScriptError(f"{what}: expected a boolean, got {_describe(v)}")


condition_truth = truth


def ternary_truth(v: Any) -> bool:
    """The condition of ``c ? a : b``: any number, non-zero is true."""
    return number(v, "?:") != 0.0


def logical_not(v: Any) -> bool:
    return number(v, "!") == 0.0


def negate(v: Any) -> float:
    return -number(v, "unary -")


def arith(op: str, a: Any, b: Any) -> float | str:
    if isinstance(a, str) and isinstance(b, str) and op == "+":
        return a + b
    if not (_is_number(a) and _is_number(b)):
        raise ScriptError(f"'{op}' needs two numbers (or two strings for +); got {_describe(a)} and {_describe(b)}")
    x, y = number(a, op), number(b, op)
    if op == "+":
        return _finite(x + y, "'+'")
    if op == "-":
        return _finite(x - y, "'-'")
    if op == "*":
        return _finite(x * y, "'*'")
    if y == 0.0:
        raise ScriptError("division by zero")
    return _finite(x / y, "'/'")


def text(v: Any) -> str:
    """A value as ``..`` writes it: integers as digits, doubles with C's ``%f``."""
    if isinstance(v, bool):
        return "1" if v else "0"
    if _is_int(v):
        return str(v)
    return "%f" % float(v)


def concat(a: Any, b: Any) -> str:
    if isinstance(a, str) and isinstance(b, str):
        return a + b
    if isinstance(a, str) and _is_number(b):
        return a + text(b)
    if isinstance(b, str) and _is_number(a):
        return text(a) + b
    raise ScriptError(f"'..' needs a string on one side at least; got {_describe(a)} and {_describe(b)}")


def compare(op: str, a: Any, b: Any) -> bool:
    if isinstance(a, str) and isinstance(b, str):
        x: Any = a
        y: Any = b
    elif isinstance(a, str) and _is_number(b):
        x, y = _string_number(a, op), number(b, op)
    elif isinstance(b, str) and _is_number(a):
        x, y = number(a, op), _string_number(b, op)
    elif _is_number(a) and _is_number(b):
        x, y = number(a, op), number(b, op)
    else:
        raise ScriptError(f"'{op}' cannot compare {_describe(a)} with {_describe(b)}")
    if op in ("==", "!="):
        same = abs(x - y) <= _FLOAT_EPS if isinstance(x, float) else x == y
        return same if op == "==" else not same
    if op == "<":
        return x < y
    if op == "<=":
        return x <= y
    if op == ">":
        return x > y
    return x >= y


def assigned(key: str, old: Any, new: Any) -> Any:
    """The value an assignment stores in entry ``key`` that holds ``old``: ``new`` converted
    to the entry's type (see the module docstring); ScriptError if it cannot be."""
    if old is None:
        return new
    if isinstance(old, str):
        if isinstance(new, str):
            return new
        raise ScriptError(f"entry '{key}' holds a string; cannot assign {_describe(new)} to it")
    if isinstance(new, str):
        if not _is_number(old):
            raise ScriptError(f"entry '{key}' holds {_describe(old)}; cannot assign {_describe(new)} to it")
        new = _string_number(new, f"assigning to '{key}'")
    if isinstance(old, bool):
        if _is_number(new):
            return new
    elif _is_int(old):
        if _is_number(new):
            value = new if isinstance(new, bool) or _is_int(new) else float(new)
            if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
                raise ScriptError(f"entry '{key}' holds an integer; cannot assign {value!r} to it")
            value = int(value)
            if not INT64_MIN <= value <= INT64_MAX:
                raise ScriptError(f"entry '{key}' holds an integer; {value} is out of the int64 range")
            return value
    elif isinstance(old, numbers.Real):
        if _is_number(new):
            return float(new)
    elif type(new) is type(old):
        return new
    raise ScriptError(f"entry '{key}' holds {_describe(old)}; cannot assign {_describe(new)} to it")
