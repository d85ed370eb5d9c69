"""BehaviorTree.CPP's script language, parsed and compiled to closures without ``eval``.

Used by ``<Script code=...>``, ``<ScriptCondition code=...>``, ``<Precondition if=...>`` and the
pre/post-condition attributes (``_skipIf``, ``_successIf``, ``_failureIf``, ``_while``,
``_onSuccess``, ``_onFailure``, ``_onHalted``, ``_post``). The grammar is BT.CPP 4's
(``scripting/operators.hpp``), lowest precedence first::

    program    := statement (';' statement)*
    statement  := NAME (':=' | '=' | '+=' | '-=' | '*=' | '/=') expression | expression
    expression := logic ['?' expression ':' logic]
    logic      := comparison (('&&' | '||') comparison)*          (one level, left to right)
    comparison := operand (('==' | '!=' | '<' | '<=' | '>' | '>=') operand)*   (chained)
    operand    := sum | concat | not
    sum        := product (('+' | '-') product)*
    product    := negation (('*' | '/') negation)*
    negation   := '-' negation | primary
    concat     := primary ('..' primary)*
    not        := '!' not | primary
    primary    := NUMBER | 'STRING' | true | false | NAME | '(' expression ')'

As in BT.CPP, ``&&`` and ``||`` share one precedence (``a || b && c`` is ``(a || b) && c``),
``a < b < c`` means ``a < b && b < c`` (evaluated left to right, stopping at the first false),
and the arithmetic, ``!`` and ``..`` operators cannot be mixed without parentheses
(``!a + 1``, ``1 + 2 .. 'x'`` are refused). Numbers: ``12``, ``0x1f``, ``1.5``, ``1e3``,
``+1``; ``.5``, ``1.`` and a unary ``+`` before anything but a digit are refused, as are an
integer literal beyond int64 and a trailing ``;``. NAME is a blackboard entry of the node's
scope (``@name``: the root scope). ``:=`` creates an entry or assigns an existing one, ``=`` and
the compound forms need it to exist. What each operator accepts and what an assignment stores
are BT.CPP's rules, in `labdrone.bt.script_values`. Rejected when the tree is loaded, with
the column: anything outside this grammar — bitwise operators, ``%``, function calls, member
access, enum literals, nesting deeper than 32.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from . import script_values as v
from .blackboard import Blackboard
from .script_values import ScriptError

__all__ = ["ScriptError", "Script", "compile_script"]

Evaluator = Callable[[Blackboard], Any]

_TOKEN = re.compile(r"""
    (?P<ws>\s+)
  | (?P<number>[+]?(?:0[xX][0-9a-fA-F]+|\d+\.\d+(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+|\d+))
  | (?P<string>'[^']*'|"[^"]*")
  | (?P<name>@?[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op>:=|\+=|-=|\*=|/=|==|!=|<=|>=|&&|\|\||\.\.|[-+*/<>=!()?:;])
""", re.VERBOSE)

_ASSIGN = ("=", ":=", "+=", "-=", "*=", "/=")
_COMPARE = ("==", "!=", "<", "<=", ">", ">=")
_MAX_DEPTH = 32  # each level costs several Python frames when the compiled closures run
_GROUP_NAMES = {"math": "arithmetic (+ - * /)", "not": "'!'", "concat": "'..'"}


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
            elif ch == "." and source[pos + 1:pos + 2].isdigit():
                hint = " (a number needs a digit before the point: 0.5)"
            raise ScriptError(f"unsupported character {ch!r}{hint}", column=pos + 1)
        kind = m.lastgroup or ""
        text = m.group()
        if kind == "number" and m.end() < len(source) and (source[m.end()] == "." and
                                                            source[m.end():m.end() + 2] != ".."
                                                            or source[m.end()].isalnum() or source[m.end()] == "_"):
            raise ScriptError(f"invalid suffix on the number {text!r}", column=m.end() + 1)
        if kind == "number" and text[0] == "+" and tokens and _operand_ends(tokens[-1]):
            # '1 +2' is a sum: the sign belongs to the literal only where an operand starts
            tokens.append(_Tok("op", "+", pos + 1))
            pos += 1
            continue
        if kind != "ws":
            tokens.append(_Tok(kind, text, pos + 1))
        pos = m.end()
    tokens.append(_Tok("end", "", len(source) + 1))
    return tokens


def _operand_ends(tok: _Tok) -> bool:
    return tok.kind in ("number", "string", "name") or (tok.kind == "op" and tok.text == ")")


def _read(key: str) -> Evaluator:
    def read(bb: Blackboard) -> Any:
        try:
            value = bb.get(key)
        except KeyError:
            raise ScriptError(f"blackboard entry '{key}' has not been written") from None
        if value is None:
            raise ScriptError(f"blackboard entry '{key}' holds no value")
        return value
    return read


def _binary(fn: Callable[[Any, Any], Any], a: Evaluator, b: Evaluator) -> Evaluator:
    return lambda bb: fn(a(bb), b(bb))


def _logic(op: str, a: Evaluator, b: Evaluator) -> Evaluator:
    def logic(bb: Blackboard) -> bool:
        x, y = a(bb), b(bb)  # both sides, as BT.CPP
        if isinstance(x, str) or isinstance(y, str):
            raise ScriptError(f"'{op}' needs numbers or booleans; got {x!r} and {y!r}")
        lx, ly = v.truth(x, op), v.truth(y, op)
        return (lx and ly) if op == "&&" else (lx or ly)
    return logic


def _chain(ops: list[str], operands: list[Evaluator]) -> Evaluator:
    def chain(bb: Blackboard) -> bool:
        left = operands[0](bb)
        for op, operand in zip(ops, operands[1:]):
            right = operand(bb)
            if not v.compare(op, left, right):
                return False
            left = right
        return True
    return chain


class _Parser:
    def __init__(self, source: str):
        self.tokens = _tokenize(source)
        self.i = 0
        self.depth = 0
        self.groups: list[str | None] = [None]  # operator group used in each parenthesis level

    @property
    def tok(self) -> _Tok:
        return self.tokens[self.i]

    def take(self) -> _Tok:
        tok = self.tokens[self.i]
        self.i += 1
        return tok

    def at(self, *texts: str) -> bool:
        return self.tok.kind == "op" and self.tok.text in texts

    def expect(self, text: str) -> None:
        if not self.at(text):
            raise ScriptError(f"expected '{text}', got {self._describe(self.tok)}", column=self.tok.column)
        self.i += 1

    @staticmethod
    def _describe(tok: _Tok) -> str:
        return "the end of the script" if tok.kind == "end" else f"'{tok.text}'"

    def group(self, name: str, tok: _Tok) -> None:
        """Use an operator of ``name``'s group; BT.CPP refuses mixing groups without parentheses."""
        used = self.groups[-1]
        if used is None:
            self.groups[-1] = name
        elif used != name:
            raise ScriptError(f"{_GROUP_NAMES[name]} cannot be mixed with {_GROUP_NAMES[used]} without parentheses",
                              column=tok.column)

    def nested(self, parse: Callable[[], Evaluator]) -> Evaluator:
        self.groups.append(None)
        inner = parse()
        self.groups.pop()
        return inner

    def nest(self) -> None:
        self.depth += 1
        if self.depth > _MAX_DEPTH:
            raise ScriptError(f"expression nested deeper than {_MAX_DEPTH} levels", column=self.tok.column)

    def program(self) -> list[Evaluator]:
        if self.tok.kind == "end":
            raise ScriptError("empty script", column=1)
        statements = [self.statement()]
        while self.at(";"):
            self.i += 1
            if self.tok.kind == "end":
                raise ScriptError("unexpected ';' at the end of the script", column=self.tokens[self.i - 1].column)
            statements.append(self.statement())
        if self.tok.kind != "end":
            raise ScriptError(f"expected ';' or the end of the script, got {self._describe(self.tok)}",
                              column=self.tok.column)
        return statements

    def statement(self) -> Evaluator:
        self.groups = [None]
        nxt = self.tokens[self.i + 1]
        if self.tok.kind == "name" and nxt.kind == "op" and nxt.text in _ASSIGN:
            key = Blackboard.check_key(self.take().text)
            op = self.take().text
            return self._assignment(key, op, self.expression())
        return self.expression()

    @staticmethod
    def _assignment(key: str, op: str, value: Evaluator) -> Evaluator:
        def assign(bb: Blackboard) -> Any:
            exists = bb.contains(key)
            if not exists and op != ":=":
                raise ScriptError(f"'{key} {op} ...': entry '{key}' does not exist (create it with ':=')")
            new = value(bb)
            if not exists:
                bb.set(key, new)
                return new
            old = bb.get(key)
            if op not in (":=", "="):
                if old is None:
                    raise ScriptError(f"'{key} {op} ...': entry '{key}' holds no value")
                if isinstance(new, str) or isinstance(old, str):
                    if not (op == "+=" and isinstance(new, str) and isinstance(old, str)):
                        raise ScriptError(f"'{op}' needs numbers (or two strings for +=); entry '{key}' holds "
                                          f"{old!r}, the right side is {new!r}")
                new = v.arith(op[0], old, new)
            stored = v.assigned(key, old, new)
            bb.set(key, stored)
            return stored
        return assign

    def expression(self) -> Evaluator:
        self.nest()
        cond = self.logic()
        self.depth -= 1
        if self.at("?"):
            self.i += 1
            then = self.nested(self.expression)
            self.expect(":")
            self.nest()
            other = self.logic()
            self.depth -= 1
            if self.at("?"):
                raise ScriptError("?: cannot be chained; add parentheses", column=self.tok.column)
            return lambda bb: then(bb) if v.ternary_truth(cond(bb)) else other(bb)
        return cond

    def logic(self) -> Evaluator:
        left = self.comparison()
        while self.at("&&", "||"):
            op = self.take().text
            left = _logic(op, left, self.comparison())
        return left

    def comparison(self) -> Evaluator:
        first = self.operand()
        ops: list[str] = []
        operands = [first]
        while self.at(*_COMPARE):
            ops.append(self.take().text)
            operands.append(self.operand())
        if not ops:
            return first
        if len(ops) == 1:
            op, right = ops[0], operands[1]
            return lambda bb: v.compare(op, first(bb), right(bb))
        return _chain(ops, operands)

    def operand(self) -> Evaluator:
        if self.at("!"):
            return self.logical_not()
        left = self.sum()
        while self.at(".."):
            self.group("concat", self.take())
            left = _binary(v.concat, left, self.sum())
        return left

    def logical_not(self) -> Evaluator:
        self.group("not", self.take())
        self.nest()
        operand = self.logical_not() if self.at("!") else self.primary()
        self.depth -= 1
        if self.at("+", "-", "*", "/", ".."):
            self.group("math" if self.tok.text != ".." else "concat", self.tok)
        return lambda bb: v.logical_not(operand(bb))

    def sum(self) -> Evaluator:
        left = self.product()
        while self.at("+", "-"):
            tok = self.take()
            self.group("math", tok)
            op = tok.text
            left = (lambda o, a, b: lambda bb: v.arith(o, a(bb), b(bb)))(op, left, self.product())
        return left

    def product(self) -> Evaluator:
        left = self.negation()
        while self.at("*", "/"):
            tok = self.take()
            self.group("math", tok)
            op = tok.text
            left = (lambda o, a, b: lambda bb: v.arith(o, a(bb), b(bb)))(op, left, self.negation())
        return left

    def negation(self) -> Evaluator:
        if self.at("-"):
            self.group("math", self.take())
            self.nest()
            operand = self.negation()
            self.depth -= 1
            return lambda bb: v.negate(operand(bb))
        if self.at("+"):
            raise ScriptError("unary '+' is not supported (a sign belongs to a number: +1)", column=self.tok.column)
        if self.at("!"):
            self.group("not", self.tok)
        return self.primary()

    def primary(self) -> Evaluator:
        tok = self.take()
        if tok.kind == "number":
            value = self._number(tok)
            return lambda bb: value
        if tok.kind == "string":
            string = tok.text[1:-1]
            return lambda bb: string
        if tok.kind == "name":
            if tok.text in ("true", "false"):
                flag = tok.text == "true"
                return lambda bb: flag
            if self.at("("):
                raise ScriptError(f"function calls are not supported ('{tok.text}(')", column=self.tok.column)
            Blackboard.check_key(tok.text)
            return _read(tok.text)
        if tok.kind == "op" and tok.text == "(":
            inner = self.nested(self.expression)
            self.expect(")")
            return inner
        raise ScriptError(f"expected a value, got {self._describe(tok)}", column=tok.column)

    @staticmethod
    def _number(tok: _Tok) -> int | float:
        text = tok.text.lstrip("+")
        try:
            if text[:2].lower() == "0x":
                literal: int | float = int(text, 16)
            elif any(c in text for c in ".eE"):
                literal = float(text)
                v.number(literal, f"number {tok.text}")
            else:
                literal = int(text)
        except (ValueError, ScriptError) as exc:  # more digits than int() accepts, or beyond a double
            raise ScriptError(f"bad number {tok.text!r}: {exc}", column=tok.column) from None
        if isinstance(literal, int) and not v.INT64_MIN <= literal <= v.INT64_MAX:
            raise ScriptError(f"bad number {tok.text!r}: integer literals must fit in int64", column=tok.column)
        return literal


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
        """Execute and read the result as a boolean (conditions): a boolean, an integer 0 or 1,
        or a double (non-zero is true); anything else is a ScriptError."""
        value = self.run(bb)
        if isinstance(value, str):
            raise ScriptError(f"a condition must give a boolean; got the string {value!r}")
        return v.condition_truth(value, "condition")


def compile_script(source: str) -> Script:
    """Parse ``source``; raises ScriptError with the 1-based column of the first problem."""
    if not isinstance(source, str):
        raise ScriptError(f"a script must be a string; got {type(source).__name__}")
    return Script(source, tuple(_Parser(source).program()))
