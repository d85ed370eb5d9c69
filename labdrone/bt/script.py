"""The BehaviorTree.CPP script language subset, parsed and compiled without ``eval``.

Used by ``<Script code=...>``, ``<ScriptCondition code=...>`` and the pre/post-condition
attributes (``_skipIf``, ``_successIf``, ``_failureIf``, ``_while``, ``_onSuccess``, ``_onFailure``,
``_onHalted``, ``_post``). Grammar, lowest precedence first::

    program    := statement (';' statement)* [';']
    statement  := NAME ('=' | ':=' | '+=' | '-=' | '*=' | '/=') expression | expression
    expression := or ['?' expression ':' expression]
    or         := and (('||' | 'or') and)*
    and        := comparison (('&&' | 'and') comparison)*
    comparison := concat [('==' | '!=' | '<' | '<=' | '>' | '>=') concat]
    concat     := sum ('..' sum)*
    sum        := product (('+' | '-') product)*
    product    := unary (('*' | '/') unary)*
    unary      := ('-' | '+' | '!' | 'not') unary | primary
    primary    := NUMBER | 'STRING' | true | false | NAME | '(' expression ')'

NAME is a blackboard entry of the node's scope (``@name``: the root scope). ``:=`` creates or
overwrites an entry, ``=`` and the compound forms need it to exist (as in BT.CPP). Numbers are
evaluated as IEEE doubles, as in BT.CPP: arithmetic is done in ``float``, and a result that is not
finite (``1e308 * 10``, ``x := x * x`` repeated) is a `ScriptError`, never an unbounded Python int
or an ``inf`` in the blackboard. A result of integer operands that is a whole number within
±2**53 (where doubles are exact) is stored as an ``int``, the same value, so int-typed ports read
it; literals and entries are read the same way. A string entry that spells a number is read as
that number where a number is needed (entries written by ``SetBlackboard`` are strings, as in BT.CPP); ``'true'``/``'false'``
likewise where a boolean is needed. Anything else — bitwise operators, function calls, member
access, chained comparisons, enum literals — is rejected when the tree is loaded.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .blackboard import Blackboard

__all__ = ["ScriptError", "Script", "compile_script"]

Value = bool | int | float | str
Evaluator = Callable[[Blackboard], Any]


class ScriptError(ValueError):
    """A script that does not parse (``column`` is 1-based), or fails while it runs (``column`` 0)."""

    def __init__(self, message: str, *, column: int = 0):
        self.message = message
        self.column = column
        super().__init__(f"{message} (column {column})" if column else message)


_TOKEN = re.compile(r"""
    (?P<ws>\s+)
  | (?P<number>0[xX][0-9a-fA-F]+|(?:\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?)
  | (?P<string>'[^']*'|"[^"]*")
  | (?P<name>@?[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op>:=|\+=|-=|\*=|/=|==|!=|<=|>=|&&|\|\||\.\.|[-+*/<>=!()?:;])
""", re.VERBOSE)

_KEYWORDS = {"and": "&&", "or": "||", "not": "!"}
_ASSIGN = ("=", ":=", "+=", "-=", "*=", "/=")
_COMPARE = ("==", "!=", "<", "<=", ">", ">=")
_MAX_DEPTH = 32  # each level costs several Python frames when the compiled closures run


@dataclass(frozen=True)
class _Tok:
    kind: str  # number, string, name, op, end
    text: str
    column: int


def _tokenize(source: str) -> list[_Tok]:
    tokens: list[_Tok] = []
    pos = 0
    while pos < len(source):
        m = _TOKEN.match(source, pos)
        if m is None:
            ch = source[pos]
            hint = ""
            if ch in "&|^~":
                hint = " (bitwise operators are not supported; use && || for logic)"
            elif ch in "'\"":
                hint = " (unterminated string)"
            raise ScriptError(f"unsupported character {ch!r}{hint}", column=pos + 1)
        kind = m.lastgroup or ""
        text = m.group()
        if kind != "ws":
            if kind == "name" and text in _KEYWORDS:
                kind, text = "op", _KEYWORDS[text]
            tokens.append(_Tok(kind, text, pos + 1))
        pos = m.end()
    tokens.append(_Tok("end", "", len(source) + 1))
    return tokens


# --- value rules (run time) ----------------------------------------------------------------

_EXACT = 2 ** 53  # every integer up to this magnitude is exact in a double


def _double(x: float, what: str, *, integral: bool) -> int | float:
    """A double result: ScriptError if not finite; an exact whole number of integer operands as int."""
    if not math.isfinite(x):
        raise ScriptError(f"{what}: the result is not a finite number ({x!r}); script numbers are doubles")
    if integral and x.is_integer() and abs(x) <= _EXACT:
        return int(x)
    return x


def _number(v: Any, what: str) -> int | float:
    """``v`` as a script number: a finite double (an int within ±2**53 stays an int)."""
    if isinstance(v, bool):
        raise ScriptError(f"{what}: expected a number, got the boolean {v}")
    if isinstance(v, int):
        if abs(v) <= _EXACT:
            return v
        try:
            return _double(float(v), what, integral=False)
        except OverflowError:
            raise ScriptError(f"{what}: {v} does not fit in a double") from None
    if isinstance(v, float):
        return _double(v, what, integral=False)
    if isinstance(v, str):
        text = v.strip()
        try:
            return _number(int(text, 10), what)
        except ValueError:
            pass
        try:
            value = float(text)
        except ValueError:
            pass
        else:
            return _double(value, what, integral=False)
    raise ScriptError(f"{what}: expected a number, got {v!r}")


def _truth(v: Any, what: str) -> bool:
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, float)):
        return v != 0
    if isinstance(v, str):
        low = v.strip().lower()
        if low in ("true", "1"):
            return True
        if low in ("false", "0"):
            return False
    raise ScriptError(f"{what}: expected a boolean, got {v!r}")


def _compare(op: str, a: Any, b: Any) -> bool:
    if not (isinstance(a, str) and isinstance(b, str)):  # two strings compare as text
        if isinstance(a, bool) or isinstance(b, bool):
            if op not in ("==", "!="):
                raise ScriptError(f"'{op}' cannot order booleans ({a!r}, {b!r})")
            a, b = _truth(a, op), _truth(b, op)
        else:
            a, b = _number(a, op), _number(b, op)
    if op == "==":
        return a == b
    if op == "!=":
        return a != b
    if op == "<":
        return a < b
    if op == "<=":
        return a <= b
    if op == ">":
        return a > b
    return a >= b


def _arith(op: str, a: Any, b: Any) -> int | float:
    x, y = _number(a, op), _number(b, op)
    integral = isinstance(x, int) and isinstance(y, int)
    fx, fy = float(x), float(y)  # exact: |x|, |y| <= 2**53 or already doubles
    if op == "+":
        r = fx + fy
    elif op == "-":
        r = fx - fy
    elif op == "*":
        r = fx * fy
    else:
        if fy == 0.0:
            raise ScriptError("division by zero")
        r = fx / fy
    return _double(r, f"'{op}'", integral=integral)


def _read(key: str) -> Evaluator:
    def read(bb: Blackboard) -> Any:
        try:
            return bb.get(key)
        except KeyError:
            raise ScriptError(f"blackboard entry '{key}' has not been written") from None
    return read


# --- parser --------------------------------------------------------------------------------

class _Parser:
    def __init__(self, source: str):
        self.tokens = _tokenize(source)
        self.i = 0
        self.depth = 0

    @property
    def tok(self) -> _Tok:
        return self.tokens[self.i]

    def take(self) -> _Tok:
        tok = self.tokens[self.i]
        self.i += 1
        return tok

    def expect(self, text: str) -> None:
        if self.tok.text != text or self.tok.kind != "op":
            raise ScriptError(f"expected '{text}', got {self._describe(self.tok)}", column=self.tok.column)
        self.i += 1

    @staticmethod
    def _describe(tok: _Tok) -> str:
        return "the end of the script" if tok.kind == "end" else f"'{tok.text}'"

    def program(self) -> list[Evaluator]:
        statements = []
        while True:
            if self.tok.kind == "end":
                break
            statements.append(self.statement())
            if self.tok.kind == "op" and self.tok.text == ";":
                self.i += 1
                continue
            if self.tok.kind != "end":
                raise ScriptError(f"expected ';' or the end of the script, got {self._describe(self.tok)}",
                                  column=self.tok.column)
        if not statements:
            raise ScriptError("empty script", column=1)
        return statements

    def statement(self) -> Evaluator:
        nxt = self.tokens[self.i + 1]
        if self.tok.kind == "name" and nxt.kind == "op" and nxt.text in _ASSIGN:
            key = self.take().text
            op = self.take().text
            value = self.expression()
            return self._assignment(key, op, value)
        return self.expression()

    @staticmethod
    def _assignment(key: str, op: str, value: Evaluator) -> Evaluator:
        if op == ":=":
            def create(bb: Blackboard) -> Any:
                v = value(bb)
                bb.set(key, v)
                return v
            return create

        def assign(bb: Blackboard) -> Any:
            if not bb.contains(key):
                raise ScriptError(f"'{key} {op} ...': entry '{key}' does not exist (create it with ':=')")
            v = value(bb)
            if op != "=":
                v = _arith(op[0], bb.get(key), v)
            bb.set(key, v)
            return v
        return assign

    def nest(self) -> None:
        self.depth += 1
        if self.depth > _MAX_DEPTH:
            raise ScriptError(f"expression nested deeper than {_MAX_DEPTH} levels", column=self.tok.column)

    def expression(self) -> Evaluator:
        self.nest()
        cond = self.logic_or()
        self.depth -= 1
        if self.tok.kind == "op" and self.tok.text == "?":
            self.i += 1
            then = self.expression()
            self.expect(":")
            other = self.expression()
            return lambda bb: then(bb) if _truth(cond(bb), "?:") else other(bb)
        return cond

    def logic_or(self) -> Evaluator:
        left = self.logic_and()
        while self.tok.kind == "op" and self.tok.text == "||":
            self.i += 1
            right = self.logic_and()
            left = (lambda a, b: lambda bb: _truth(a(bb), "||") or _truth(b(bb), "||"))(left, right)
        return left

    def logic_and(self) -> Evaluator:
        left = self.comparison()
        while self.tok.kind == "op" and self.tok.text == "&&":
            self.i += 1
            right = self.comparison()
            left = (lambda a, b: lambda bb: _truth(a(bb), "&&") and _truth(b(bb), "&&"))(left, right)
        return left

    def comparison(self) -> Evaluator:
        left = self.concat()
        if self.tok.kind == "op" and self.tok.text in _COMPARE:
            op = self.take().text
            right = self.concat()
            if self.tok.kind == "op" and self.tok.text in _COMPARE:
                raise ScriptError("chained comparisons are not supported; combine them with &&",
                                  column=self.tok.column)
            return lambda bb: _compare(op, left(bb), right(bb))
        return left

    def concat(self) -> Evaluator:
        left = self.sum()
        while self.tok.kind == "op" and self.tok.text == "..":
            self.i += 1
            right = self.sum()
            left = (lambda a, b: lambda bb: _text(a(bb)) + _text(b(bb)))(left, right)
        return left

    def sum(self) -> Evaluator:
        left = self.product()
        while self.tok.kind == "op" and self.tok.text in ("+", "-"):
            op = self.take().text
            right = self.product()
            left = (lambda o, a, b: lambda bb: _arith(o, a(bb), b(bb)))(op, left, right)
        return left

    def product(self) -> Evaluator:
        left = self.unary()
        while self.tok.kind == "op" and self.tok.text in ("*", "/"):
            op = self.take().text
            right = self.unary()
            left = (lambda o, a, b: lambda bb: _arith(o, a(bb), b(bb)))(op, left, right)
        return left

    def unary(self) -> Evaluator:
        if self.tok.kind == "op" and self.tok.text in ("-", "+", "!"):
            op = self.take().text
            self.nest()
            operand = self.unary()
            self.depth -= 1
            if op == "!":
                return lambda bb: not _truth(operand(bb), "!")
            if op == "-":
                return lambda bb: -_number(operand(bb), "unary -")
            return lambda bb: _number(operand(bb), "unary +")
        return self.primary()

    def primary(self) -> Evaluator:
        tok = self.take()
        if tok.kind == "number":
            try:
                literal = int(tok.text, 16) if tok.text[:2].lower() == "0x" else (
                    float(tok.text) if any(c in tok.text for c in ".eE") else int(tok.text))
                value: Value = _number(literal, f"number {tok.text}")
            except ValueError as exc:  # more digits than int() accepts, or beyond a double (1e999)
                raise ScriptError(f"bad number: {exc}", column=tok.column) from None
            return lambda bb: value
        if tok.kind == "string":
            text = tok.text[1:-1]
            return lambda bb: text
        if tok.kind == "name":
            if tok.text in ("true", "false"):
                flag = tok.text == "true"
                return lambda bb: flag
            nxt = self.tok
            if nxt.kind == "op" and nxt.text == "(":
                raise ScriptError(f"function calls are not supported ('{tok.text}(')", column=nxt.column)
            Blackboard.check_key(tok.text)
            return _read(tok.text)
        if tok.kind == "op" and tok.text == "(":
            inner = self.expression()
            self.expect(")")
            return inner
        raise ScriptError(f"expected a value, got {self._describe(tok)}", column=tok.column)


def _text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return v if isinstance(v, str) else repr(v) if isinstance(v, float) else str(v)


@dataclass(frozen=True, eq=False)
class Script:
    """A compiled script: ``run(bb)`` executes every statement and returns the last value."""

    source: str
    statements: tuple[Evaluator, ...]

    def run(self, bb: Blackboard) -> Any:
        """Execute against ``bb``; raises ScriptError when a value has the wrong type or is missing."""
        value: Any = None
        for statement in self.statements:
            value = statement(bb)
        return value

    def test(self, bb: Blackboard) -> bool:
        """Execute and read the result as a boolean (conditions)."""
        return _truth(self.run(bb), "condition")


def compile_script(source: str) -> Script:
    """Parse ``source``; raises ScriptError with the 1-based column of the first problem."""
    if not isinstance(source, str):
        raise ScriptError(f"a script must be a string; got {type(source).__name__}")
    return Script(source, tuple(_Parser(source).program()))
