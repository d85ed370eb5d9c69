"""The script language: values against hand-computed oracles (each checked against BehaviorTree.CPP
4, whose arithmetic gives doubles), and rejections with a column."""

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
    ("1 + 2 * 3", 7.0),
    ("(1 + 2) * 3", 9.0),
    ("7 / 2", 3.5),
    ("-3 + +1", -2.0),
    ("0x10 + 1", 17.0),
    ("0x10", 16),
    ("2.5e1", 25.0),
    ("1 < 2 && 2 <= 2", True),
    ("1 > 2 || !(3 != 3)", True),
    ("true && !false", True),
    ("true || false && false", False),  # one precedence, left to right: (true || false) && false
    ("1 < 2 < 3", True),
    ("1 < 2 < 3 < 2", False),
    ("true + 1", 2.0),
    ("'3' + '4'", "34"),
    ("'a' .. 1.5", "a1.500000"),
    ("3 == 3.0", True),
    ("'abc' == 'abc'", True),
    ("'a' .. 'b' .. 1", "ab1"),
    ("1 < 2 ? 'yes' : 'no'", "yes"),
    ("false || false ? 1 : 2", 2),
])
def test_expressions_match_oracle(code, expected):
    """Arithmetic, comparisons, logic, concatenation and ?: give BT.CPP's values and types."""
    value, _ = run(code)
    assert value == expected and type(value) is type(expected)


def test_assignments_and_sequences():
    """:= creates, = and compound forms update, ';' sequences run in order, last value returned;
    an entry keeps its type (a stays an integer, b made by arithmetic is a double)."""
    value, bb = run("a := 2; b := a * 10; a += 3; b -= a; b *= 2; b /= 4")
    assert bb.get("a") == 5 and type(bb.get("a")) is int
    assert bb.get("b") == (20 - 5) * 2 / 4 == value
    with pytest.raises(ScriptError, match="not a number"):
        compile_script("a = 'x'").run(bb)
    assert bb.get("a") == 5


def test_entries_keep_their_type():
    """BT.CPP's typing: an integer entry refuses a fraction and a string that is not a number, a
    string entry refuses a number, a double entry takes any number; a number string is read."""
    def fails(code, fragment):
        with pytest.raises(ScriptError, match=fragment):
            run(code)

    fails("a := 0; a := 1 / 2", "holds an integer")
    fails("a := 0; a += 0.5", "holds an integer")
    fails("a := 5; a := 'abc'", "not a number")
    fails("a := 'abc'; a := 5", "holds a string")
    fails("a := 0; a := 1e19", "int64")
    assert run("a := 0; a := 2.0")[1].get("a") == 2 and type(run("a := 0; a := 2.0")[1].get("a")) is int
    assert run("a := 0; a := 1 > 0")[1].get("a") == 1
    assert run("a := 1.5; a := 2")[1].get("a") == 2.0
    assert run("a := 5; a := '7'")[1].get("a") == 7
    assert run("a := 's'; a += 'x'")[1].get("a") == "sx"


def test_string_entries_are_numbers_in_comparisons_only():
    """Entries written as strings (SetBlackboard, --set) compare with numbers, 'true'/'false' as
    1/0; arithmetic and logic refuse them, as in BT.CPP."""
    assert run("level > 0.5", level="0.75")[0] is True
    assert run("n == 41", n="41")[0] is True
    assert run("ok == true", ok="true")[0] is True
    with pytest.raises(ScriptError, match="needs two numbers"):
        run("n + 1", n="41")
    with pytest.raises(ScriptError, match="needs numbers or booleans"):
        run("ok && 1 < 2", ok="true")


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
    (".5", 1),
    ("+a", 1),
    ("+ 1", 1),
    ("1.", 2),
    ("1a", 2),
    ("1;", 2),
    ("!a + 1", 4),
    ("1 + 2 .. 'x'", 7),
    ("1 ? 2 : 3 ? 4 : 5", 11),
    ("a and b", 3),
    ("a := b := 1", 8),
    ("9223372036854775808", 1),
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
    ("'a' + 1", {}, "needs two numbers"),
    ("1 .. 2", {}, "needs a string"),
    ("s && true", {"s": "maybe"}, "needs numbers or booleans"),
    ("2 && true", {}, "not a boolean"),
    ("x || true", {}, "has not been written"),  # both sides are evaluated
    ("-'x'", {}, "expected a number"),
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
    """x := x * x from the integer 2: the entry stays an integer while the square fits in int64,
    then the assignment is a ScriptError (BT.CPP refuses it too) — never a Python bigint."""
    bb = Blackboard()
    bb.set("x", 2)
    square = compile_script("x := x * x")
    seen = []
    with pytest.raises(ScriptError, match="int64"):
        for _ in range(12):  # 2**4096 at most if the result were a Python int
            square.run(bb)
            seen.append(bb.get("x"))
    assert seen == [4, 16, 256, 65536, 4294967296] and all(type(v) is int for v in seen)
    assert bb.get("x") == 2 ** 32  # the failed assignment left the entry as it was


def test_numbers_are_doubles_as_in_btcpp():
    """Arithmetic in IEEE double: 0.1 + 0.2, 6 / 3 is the double 2.0, an integer of 2**53 or more
    is refused by arithmetic (BT.CPP: loss of precision), inf/NaN refused, == within float epsilon."""
    def value(code, **entries):
        return run(code, **entries)[0]

    assert value("0.1 + 0.2") == 0.30000000000000004
    assert value("7 / 2") == 3.5 and value("6 / 3") == 2 and type(value("6 / 3")) is float
    assert value("9007199254740991 + 0") == 9007199254740991.0
    assert value("2 == 2.0000001") is True and value("1 != 1.00000001") is False
    with pytest.raises(ScriptError, match="too large"):
        value("9007199254740992 + 0")
    with pytest.raises(ScriptError, match="too large"):
        value("x + 0", x=2**60 + 1)
    with pytest.raises(ScriptError, match="not a finite number"):
        value("x > 1", x=float("inf"))
    with pytest.raises(ScriptError, match="not a finite number"):
        value("1e308 * 10")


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
