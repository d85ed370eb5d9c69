"""The script language: values against hand-computed oracles, and rejections with a column."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labdrone.bt.blackboard import Blackboard
from labdrone.bt.script import ScriptError, compile_script


def run(code, **entries):
    bb = Blackboard()
    for k, v in entries.items():
        bb.set(k, v)
    return compile_script(code).run(bb), bb


@pytest.mark.parametrize("code, expected", [
    ("1 + 2 * 3", 7),
    ("(1 + 2) * 3", 9),
    ("7 / 2", 3.5),
    ("-3 + +1", -2),
    ("0x10 + 1", 17),
    ("2.5e1", 25.0),
    ("1 < 2 && 2 <= 2", True),
    ("1 > 2 || !(3 != 3)", True),
    ("true and not false", True),
    ("3 == 3.0", True),
    ("'abc' == 'abc'", True),
    ("'a' .. 'b' .. 1", "ab1"),
    ("1 < 2 ? 'yes' : 'no'", "yes"),
    ("false || false ? 1 : 2", 2),
])
def test_expressions_match_oracle(code, expected):
    """Arithmetic, comparisons, logic, concatenation and ?: give the values C-like precedence gives."""
    value, _ = run(code)
    assert value == expected and type(value) is type(expected)


def test_assignments_and_sequences():
    """:= creates, = and compound forms update, ';' sequences run in order, last value returned."""
    value, bb = run("a := 2; b := a * 10; a += 3; b -= a; b *= 2; b /= 4; a = 'x'")
    assert bb.get("a") == "x"
    assert bb.get("b") == pytest.approx((20 - 5) * 2 / 4)
    assert value == "x"


def test_string_entries_read_as_numbers_and_booleans():
    """Entries written as strings (SetBlackboard) are used as numbers/booleans where needed."""
    assert run("n + 1", n="41")[0] == 42
    assert run("ok && 1 < 2", ok="true")[0] is True
    assert run("level > 0.5", level="0.75")[0] is True


def test_root_scope_reference():
    """@name reads and writes the root scope from a child scope."""
    root = Blackboard()
    root.set("count", 1)
    child = Blackboard(parent=root)
    compile_script("@count += 4; local := @count").run(child)
    assert root.get("count") == 5 and child.get("local") == 5 and not root.contains("local")


@pytest.mark.parametrize("code, column", [
    ("a & b", 3),
    ("a | b", 3),
    ("x ^ 2", 3),
    ("foo(1)", 4),
    ("a < b < c", 7),
    ("1 +", 4),
    ("(1 + 2", 7),
    ("a.b", 2),
    ("", 1),
    ("1 2", 3),
    ("x = ", 5),
    ("[1]", 1),
    ("a % 2", 3),
])
def test_unsupported_syntax_is_rejected_with_column(code, column):
    """Everything outside the grammar fails to compile, naming the column of the problem."""
    with pytest.raises(ScriptError) as info:
        compile_script(code)
    assert info.value.column == column


@pytest.mark.parametrize("code, entries, fragment", [
    ("missing + 1", {}, "has not been written"),
    ("x = 1", {}, "does not exist"),
    ("1 / 0", {}, "division by zero"),
    ("'a' + 1", {}, "expected a number"),
    ("true < false", {}, "cannot order"),
    ("s && true", {"s": "maybe"}, "expected a boolean"),
])
def test_runtime_errors_are_script_errors(code, entries, fragment):
    """Type errors, missing entries and division by zero raise ScriptError, nothing else."""
    with pytest.raises(ScriptError, match=fragment):
        run(code, **entries)


def test_huge_numbers_are_script_errors():
    """Literals too long for int() or beyond a double, and results too large for one, are ScriptErrors."""
    with pytest.raises(ScriptError, match="bad number") as info:
        compile_script("1 + " + "9" * 5000)
    assert info.value.column == 5
    with pytest.raises(ScriptError, match="bad number"):
        compile_script("x := 1e999")
    big = "9" * 400
    with pytest.raises(ScriptError, match="bad number"):  # 1e400 does not fit in a double
        compile_script(f"{big} * {big} / 3")
    with pytest.raises(ScriptError, match="not a finite number"):
        run("1e308 * 10")


def test_squaring_loop_ends_in_script_error_not_an_unbounded_int():
    """x := x * x from 2: exact ints while a double holds them exactly (up to 2**53), then doubles,
    then a ScriptError at the double overflow (2**1024) — never a Python bigint."""
    bb = Blackboard()
    bb.set("x", 2)
    square = compile_script("x := x * x")
    seen = []
    with pytest.raises(ScriptError, match="not a finite number"):
        for _ in range(12):  # 2**4096 at most if the result were a Python int
            square.run(bb)
            seen.append(bb.get("x"))
    assert seen[:5] == [4, 16, 256, 65536, 4294967296] and all(type(v) is int for v in seen[:5])
    assert type(seen[5]) is float and seen[5] == 2.0 ** 64  # beyond 2**53: a double
    assert len(seen) == 9 and seen[-1] == 2.0 ** 512  # 2**1024 overflows: the 10th squaring fails
    assert bb.get("x") == 2.0 ** 512  # the failed assignment left the entry as it was


def test_numbers_are_doubles_as_in_btcpp():
    """Arithmetic in IEEE double: 0.1 + 0.2, integer division giving a fraction, exact whole results
    of integers stay ints, an int entry above 2**53 is read as the nearest double, inf/NaN refused."""
    def value(code, **entries):
        return run(code, **entries)[0]

    assert value("0.1 + 0.2") == 0.30000000000000004
    assert value("7 / 2") == 3.5 and value("6 / 3") == 2 and type(value("6 / 3")) is int
    assert value("9007199254740993 + 0") == 9007199254740992.0  # 2**53 + 1 rounds to a double
    assert value("x + 0", x=2**60 + 1) == float(2**60)
    with pytest.raises(ScriptError, match="not a finite number"):
        value("x > 1", x=float("inf"))
    with pytest.raises(ScriptError, match="not a finite number"):
        value("x + 1", x="nan")


def test_deep_nesting_is_bounded():
    """Absurdly nested input is rejected instead of exhausting the Python stack."""
    compile_script("(" * 20 + "1" + ")" * 20)
    with pytest.raises(ScriptError, match="nested deeper"):
        compile_script("(" * 500 + "1" + ")" * 500)
    with pytest.raises(ScriptError, match="nested deeper"):
        compile_script("!" * 500 + "true")

TOKENS = ["a", "b", "@c", "1", "2.5", "0x1f", "'s'", "true", "false", "(", ")", "+", "-", "*", "/", "==", "!=",
          "<", "<=", ">", ">=", "&&", "||", "!", "and", "or", "not", "..", "?", ":", ";", ":=", "=", "+=", "-=",
          "*=", "/=", "&", "|", "%", "f(", ",", ".", "\"", "'", "{", "}"]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.sampled_from(TOKENS), max_size=12), st.text(max_size=6))
def test_random_scripts_compile_and_run_or_raise_script_error(tokens, noise):
    """Any token soup either compiles or raises ScriptError; running it returns or raises ScriptError."""
    source = " ".join(tokens) + noise
    try:
        script = compile_script(source)
    except ScriptError:
        return
    bb = Blackboard()
    bb.set("a", 3)
    bb.set("b", "4")
    try:
        script.run(bb)
    except ScriptError:
        pass
