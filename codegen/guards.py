"""Guard expressions: a restricted parser, a type checker and two back ends.

Guards are written in physical units ("theta_G < -30 and t_state > 0.5").
They are compiled to integer comparisons in the firmware's native units
(centidegrees, centidegrees per second, milliseconds) so that the C++ and the
Python reference interpreter evaluate exactly the same arithmetic: there is
no floating point left in a guard, hence nothing for the two to disagree on.
No eval(): the grammar is

    expr    := or
    or      := and ('or' and)*
    and     := not ('and' not)*
    not     := 'not' not | cmp
    cmp     := operand (('<'|'<='|'>'|'>='|'=='|'!=') operand)?
    operand := NUMBER | '-' NUMBER | NAME | 'abs' '(' NAME ')' | '(' expr ')' | 'true' | 'false'

A guard is ASCII, at most MAX_GUARD_CHARS long and nests parentheses and
'not' at most MAX_GUARD_DEPTH deep: the tokenizer is one pass and the
recursive parser, checker and evaluator stay far from Python's recursion
limit and the C++ compilers' nesting limits, whatever the spec holds.
"""
from __future__ import annotations

import math
import re
from collections import namedtuple
from dataclasses import dataclass

from .schema import near


# The default gait's longest guard has 85 characters and nests 1 deep.
MAX_GUARD_CHARS = 1000
MAX_GUARD_DEPTH = 16

INT32 = (-2 ** 31, 2 ** 31 - 1)
INT16 = (-2 ** 15, 2 ** 15 - 1)


@dataclass(frozen=True)
class Signal:
    """A value a guard may read, with its unit, native scale and range."""
    name: str
    kind: str          # "num", "bool", "mode"
    unit: str = ""     # physical unit, for messages
    scale: int = 1     # native integer = round(physical * scale)
    lo: float = -math.inf  # physical range the sensor can report
    hi: float = math.inf
    cxx: str = ""      # C++ expression over `s` (a const Signals&)
    doc: str = ""
    ctype: tuple = ("int32_t",) + INT32   # the firmware's type for the native value


class GuardError(Exception):
    def __init__(self, offset: int, message: str):
        super().__init__(message)
        self.offset = offset
        self.message = message


# --- AST -------------------------------------------------------------------
# The nodes are named tuples, not frozen dataclasses: a dataclass compiles six
# methods when this module is imported (~0.5 ms a class, in every tool that
# loads a spec), a named tuple one. The passes tell nodes apart by
# isinstance, never by == (which for tuples does not look at the type).
Num = namedtuple("Num", "value offset")
Name = namedtuple("Name", "name offset")
Abs = namedtuple("Abs", "arg offset")            # arg: a Name
Const = namedtuple("Const", "value offset")      # true / false
KRef = namedtuple("KRef", "name slot offset")
KRef.__doc__ = """A tunable named constant after lowering: read at run time from slot
`slot` of the gait engine's parameter table (already in native units)."""
Cmp = namedtuple("Cmp", "op left right offset")
BoolOp = namedtuple("BoolOp", "op args offset")  # op: "and" / "or"; args: a tuple of nodes
Not = namedtuple("Not", "arg offset")
Constant = namedtuple("Constant", "name value slot", defaults=(None,))
Constant.__doc__ = """A named constant of the spec (`constants:`); slot is its place in the
run-time table when it is tunable, None when it is inlined."""


# ASCII only (re.ASCII: no Unicode digits or spaces); newlines and tabs are
# spaces, so a guard folded over several YAML lines reads as one line.
_SPACE = re.compile(r"[ \t\r\n]*")
_TOKEN = re.compile(r"(?P<num>[0-9]+(?:\.[0-9]*)?|\.[0-9]+)|(?P<name>[A-Za-z_][A-Za-z_0-9]*)"
                    r"|(?P<op><=|>=|==|!=|<|>|\(|\)|-)", re.ASCII)


def _char(c: str) -> str:
    return f"'{c}'" if c.isprintable() and c.isascii() else f"U+{ord(c):04X}"


def tokenize(text: str):
    if len(text) > MAX_GUARD_CHARS:
        raise GuardError(0, f"the guard has {len(text)} characters; a guard is limited to {MAX_GUARD_CHARS}")
    pos, out, n = 0, [], len(text)
    while True:
        pos = _SPACE.match(text, pos).end()
        if pos >= n:
            break
        m = _TOKEN.match(text, pos)
        if not m:
            raise GuardError(pos, f"unexpected character {_char(text[pos])} in guard")
        out.append((m.lastgroup, m.group(), pos))
        pos = m.end()
    out.append(("end", "", n))
    return out


class _Parser:
    def __init__(self, text: str):
        self.toks = tokenize(text)
        self.i = 0
        self.depth = 0

    def deeper(self, offset: int):
        self.depth += 1
        if self.depth > MAX_GUARD_DEPTH:
            raise GuardError(offset, f"the guard nests parentheses and 'not' more than {MAX_GUARD_DEPTH} deep")

    def peek(self):
        return self.toks[self.i]

    def take(self):
        t = self.toks[self.i]
        self.i += 1
        return t

    def expect(self, value: str):
        t = self.take()
        if t[1] != value:
            raise GuardError(t[2], f"expected '{value}' but found {t[1]!r}" if t[0] != "end"
                             else f"expected '{value}' but the guard ended")
        return t

    def parse(self):
        node = self.or_()
        t = self.peek()
        if t[0] != "end":
            raise GuardError(t[2], f"unexpected {t[1]!r} after a complete expression")
        return node

    def _chain(self, word, operand):
        """operand (word operand)*: one BoolOp for a run of and's or or's."""
        first = operand()
        args = [first]
        while self.peek()[0] == "name" and self.peek()[1] == word:
            self.take()
            args.append(operand())
        return first if len(args) == 1 else BoolOp(word, tuple(args), _off(first))

    def or_(self):
        return self._chain("or", self.and_)

    def and_(self):
        return self._chain("and", self.not_)

    def not_(self):
        t = self.peek()
        if t[0] == "name" and t[1] == "not":
            self.take()
            self.deeper(t[2])
            arg = self.not_()
            self.depth -= 1
            return Not(arg, t[2])
        return self.cmp()

    def cmp(self):
        left = self.operand()
        t = self.peek()
        if t[0] == "op" and t[1] in ("<", "<=", ">", ">=", "==", "!="):
            self.take()
            right = self.operand()
            return Cmp(t[1], left, right, t[2])
        return left

    def operand(self):
        t = self.take()
        kind, val, off = t
        if kind == "num":
            return Num(float(val), off)
        if kind == "op" and val == "-":
            n = self.take()
            if n[0] != "num":
                raise GuardError(n[2], "'-' must be followed by a number")
            return Num(-float(n[1]), off)
        if kind == "op" and val == "(":
            self.deeper(off)
            inner = self.or_()
            self.expect(")")
            self.depth -= 1
            return inner
        if kind == "name":
            if val in ("and", "or", "not"):
                raise GuardError(off, f"'{val}' needs an expression before it")
            if val in ("true", "false"):
                return Const(val == "true", off)
            if val == "abs":
                self.expect("(")
                n = self.take()
                if n[0] != "name":
                    raise GuardError(n[2], "abs() takes a signal name")
                self.expect(")")
                return Abs(Name(n[1], n[2]), off)
            return Name(val, off)
        if kind == "end":
            raise GuardError(off, "the guard ended where a value was expected")
        raise GuardError(off, f"unexpected {val!r} where a value was expected")


def _off(node) -> int:
    return node.offset


def parse(text: str):
    return _Parser(text).parse()


# --- type checking and lowering to native integers ---------------------------
@dataclass(frozen=True)
class Compiled:
    """A type-checked guard with every literal already in native units."""
    tree: object
    roundings: tuple   # (physical, native, unit) where rounding happened
    cxx: str
    signals_used: frozenset
    # (constant name, Signal it was compared with, offset) for every use of a
    # named constant: the caller checks one unit per constant.
    const_uses: tuple = ()


class Checker:
    def __init__(self, signals: dict, modes: list, constants: dict | None = None):
        self.signals = signals
        self.modes = modes
        self.constants = constants or {}
        self.roundings: list = []
        self.used: set = set()
        self.const_uses: list = []

    def is_const(self, node) -> bool:
        return isinstance(node, Name) and node.name in self.constants and node.name not in self.signals

    def sig(self, name: Name) -> Signal:
        s = self.signals.get(name.name)
        if s is None:
            if name.name in self.modes:
                raise GuardError(name.offset, f"mode name '{name.name}' can only be compared with 'mode' (mode == {name.name})")
            # a guard names signals and the spec's constants: the nearest of either
            raise GuardError(name.offset, f"unknown signal '{name.name}'"
                             f"{near(name.name, list(self.signals) + list(self.constants) + ['abs'])}")
        self.used.add(s.name)
        return s

    def kind_of(self, node) -> str:
        if isinstance(node, Cmp):
            return "bool"
        if isinstance(node, Num):
            return "lit"
        if isinstance(node, Const):
            return "bool"
        if isinstance(node, Abs):
            s = self.sig(node.arg)
            if s.kind != "num":
                raise GuardError(node.offset, f"abs() needs a numeric signal; '{s.name}' is {s.kind}")
            return "num"
        if isinstance(node, Name):
            if node.name in self.modes and node.name not in self.signals:
                return "modelit"
            if self.is_const(node):
                return "lit"
            return self.sig(node).kind
        if isinstance(node, (Cmp, BoolOp, Not)):
            return "bool"
        raise AssertionError(node)

    def lower(self, node):
        """Return (lowered tree, C++ text), checking types on the way."""
        if isinstance(node, Const):
            return node, "true" if node.value else "false"
        if isinstance(node, Name):
            s = self.sig(node)
            if s.kind != "bool":
                raise GuardError(node.offset, f"'{s.name}' is a {s.kind} signal ({s.unit}); compare it with a value")
            return node, s.cxx
        if isinstance(node, Not):
            if self.kind_of(node.arg) != "bool":
                raise GuardError(node.offset, "'not' needs a condition, not a value")
            arg, cx = self.lower(node.arg)
            return Not(arg, node.offset), f"!({cx})"
        if isinstance(node, BoolOp):
            parts, texts = [], []
            for a in node.args:
                if self.kind_of(a) != "bool":
                    raise GuardError(_off(a), f"'{node.op}' joins conditions; this is a value")
                la, ca = self.lower(a)
                parts.append(la)
                texts.append(f"({ca})")
            return BoolOp(node.op, tuple(parts), node.offset), (" && " if node.op == "and" else " || ").join(texts)
        if isinstance(node, Cmp):
            return self.lower_cmp(node)
        if isinstance(node, (Num, Abs)):
            raise GuardError(node.offset, "a guard must be a condition (a comparison), not a bare value")
        raise AssertionError(node)

    def operand_cxx(self, node) -> str:
        if isinstance(node, Abs):
            return f"abs32({self.sig(node.arg).cxx})"
        return self.sig(node).cxx

    def lower_cmp(self, node: Cmp):
        for a, b in ((node.left, node.right), (node.right, node.left)):
            if (isinstance(a, Name) and a.name in self.signals and self.signals[a.name].kind == "mode"
                    and isinstance(b, Name) and b.name not in self.modes and b.name not in self.signals):
                raise GuardError(b.offset, f"unknown mode '{b.name}'{near(b.name, self.modes)} (modes: {', '.join(self.modes)})")
        lk, rk = self.kind_of(node.left), self.kind_of(node.right)
        cop = node.op
        # mode == walk
        if "mode" in (lk, rk) or "modelit" in (lk, rk):
            if {lk, rk} != {"mode", "modelit"}:
                raise GuardError(node.offset, "'mode' can only be compared with a mode name (" + ", ".join(self.modes) + ")")
            if cop not in ("==", "!="):
                raise GuardError(node.offset, f"modes can only be compared with == or !=, not {cop}")
            mode_node = node.left if lk == "mode" else node.right
            lit = node.right if lk == "mode" else node.left
            sig = self.sig(mode_node)
            idx = self.modes.index(lit.name)
            return Cmp(cop, mode_node, Num(idx, lit.offset), node.offset), f"{sig.cxx} {cop} {idx}"
        if lk == "bool" or rk == "bool":
            raise GuardError(node.offset, "conditions cannot be compared with <, >, ==; combine them with and / or / not")
        if lk == "lit" and rk == "lit":
            raise GuardError(node.offset, "comparing two numbers is constant; compare a signal with a value")
        if lk == "num" and rk == "num":
            sl = self.sig(node.left.arg if isinstance(node.left, Abs) else node.left)
            sr = self.sig(node.right.arg if isinstance(node.right, Abs) else node.right)
            if sl.unit != sr.unit:
                raise GuardError(node.offset, f"cannot compare '{sl.name}' ({sl.unit}) with '{sr.name}' ({sr.unit})")
            if sl is sr and isinstance(node.left, Abs) == isinstance(node.right, Abs):
                # constant, and g++ -Werror=tautological-compare rejects it
                raise GuardError(node.offset, f"comparing '{sl.name}' with itself is constant; compare it with a value")
            return node, f"{self.operand_cxx(node.left)} {cop} {self.operand_cxx(node.right)}"
        # signal vs literal
        sig_node, lit = (node.left, node.right) if lk == "num" else (node.right, node.left)
        sig = self.sig(sig_node.arg if isinstance(sig_node, Abs) else sig_node)
        if self.is_const(lit):
            c = self.constants[lit.name]
            self.const_uses.append((c.name, sig, lit.offset))
            if c.slot is not None:
                # tunable: the firmware reads the value in force, not the spec's
                k = KRef(c.name, c.slot, lit.offset)
                lowered = Cmp(cop, sig_node, k, node.offset) if lk == "num" else Cmp(cop, k, sig_node, node.offset)
                kx = f"s.k[{c.slot}]"
                sx = self.operand_cxx(sig_node)
                return lowered, (f"{sx} {cop} {kx}" if lk == "num" else f"{kx} {cop} {sx}")
            lit = Num(c.value, lit.offset)
        native = lit.value * sig.scale
        ctype, tlo, thi = sig.ctype
        # at or past the type's limits the comparison is constant (and
        # -Wtype-limits, an error under -Werror, says so)
        if not (tlo < native < thi) or not (tlo < round(native) < thi):
            raise GuardError(lit.offset, f"{lit.value:g} {sig.unit} is at or beyond the limits of the firmware's "
                             f"{ctype} '{sig.name}' ({tlo / sig.scale:g} to {thi / sig.scale:g} {sig.unit}), "
                             "so the comparison could never change")
        rounded = int(round(native))
        if abs(native - rounded) > 1e-9:
            self.roundings.append((lit.value, rounded, sig.unit, sig.scale))
        nlit = Num(rounded, lit.offset)
        lowered = Cmp(cop, sig_node, nlit, node.offset) if lk == "num" else Cmp(cop, nlit, sig_node, node.offset)
        left = self.operand_cxx(sig_node) if lk == "num" else f"{rounded}L"
        right = f"{rounded}L" if lk == "num" else self.operand_cxx(sig_node)
        return lowered, f"{left} {cop} {right}"


def compile_guard(text: str, signals: dict, modes: list, constants: dict | None = None) -> Compiled:
    if not isinstance(text, str) or not text.strip():
        raise GuardError(0, "a guard must be a non-empty expression string")
    tree = parse(text)
    chk = Checker(signals, modes, constants)
    if chk.kind_of(tree) != "bool":
        raise GuardError(_off(tree), "a guard must be a condition (a comparison), not a bare value")
    lowered, cxx = chk.lower(tree)
    return Compiled(lowered, tuple(chk.roundings), cxx, frozenset(chk.used), tuple(chk.const_uses))


# --- evaluation (the reference interpreter's half) ---------------------------
def evaluate(tree, values: dict) -> bool:
    """Evaluate a lowered guard over native integer signal values."""
    if isinstance(tree, Const):
        return tree.value
    if isinstance(tree, Name):
        return bool(values[tree.name])
    if isinstance(tree, Not):
        return not evaluate(tree.arg, values)
    if isinstance(tree, BoolOp):
        if tree.op == "and":
            return all(evaluate(a, values) for a in tree.args)
        return any(evaluate(a, values) for a in tree.args)
    if isinstance(tree, Cmp):
        a, b = _num(tree.left, values), _num(tree.right, values)
        return {"<": a < b, "<=": a <= b, ">": a > b, ">=": a >= b, "==": a == b, "!=": a != b}[tree.op]
    raise AssertionError(tree)


def _num(node, values) -> int:
    if isinstance(node, Num):
        return int(node.value)
    if isinstance(node, KRef):
        return int(values["__k"][node.slot])
    if isinstance(node, Abs):
        return abs(int(values[node.arg.name]))
    return int(values[node.name])


# --- "can never hold" analysis -----------------------------------------------
def never_holds(tree, signals: dict) -> str | None:
    """A reason the guard can never be true given sensor ranges, or None.

    Decides the common cases only: an atomic comparison outside a signal's
    range, and a conjunction whose bounds on one signal do not overlap.
    """
    def bounds(node):
        # returns {signal: (lo, hi)} in native units for a comparison, or None
        if not isinstance(node, Cmp) or node.op == "!=":
            return None
        if node.op == "==":
            # mode == roll and mode == walk: one value cannot be two
            if isinstance(node.left, Name) and isinstance(node.right, Num) and node.left.name in signals:
                return {("=", node.left.name): (node.right.value, node.right.value, signals[node.left.name])}
            return None
        oriented = _signal_first(node)
        if oriented is None:
            return None
        target, lit, op = oriented
        name = target.arg.name if isinstance(target, Abs) else target.name
        s = signals[name]
        if s.kind != "num":
            return None
        lo, hi = s.lo * s.scale, s.hi * s.scale
        if isinstance(target, Abs):
            lo, hi = 0.0, max(abs(lo), abs(hi))
        key = ("abs" if isinstance(target, Abs) else "", name)
        if op in ("<", "<="):
            hi2 = lit - (1 if op == "<" else 0)
            return {key: (lo, min(hi, hi2), s)}
        lo2 = lit + (1 if op == ">" else 0)
        return {key: (max(lo, lo2), hi, s)}

    atoms = [tree] if isinstance(tree, Cmp) else (list(tree.args) if isinstance(tree, BoolOp) and tree.op == "and" else [])
    merged: dict = {}
    for a in atoms:
        b = bounds(a)
        if not b:
            continue
        for key, (lo, hi, s) in b.items():
            plo, phi = merged.get(key, (-math.inf, math.inf, s))[:2]
            lo, hi = max(lo, plo), min(hi, phi)
            merged[key] = (lo, hi, s)
            if lo > hi:
                kind, name = key
                if kind == "=":
                    return f"{name} cannot equal two different values at once"
                return f"the conditions on {_target_text(name, kind == 'abs')} cannot all hold ({_range_text(s, kind == 'abs')})"
    return None


_MIRROR = {"<": ">", "<=": ">=", ">": "<", ">=": "<="}


def _target_text(name: str, of_abs: bool) -> str:
    return f"abs({name})" if of_abs else name


def _range_text(sig, of_abs: bool) -> str:
    """What a signal (or its abs) ranges over, in physical units: abs of
    [-180, 180] is [0, 180]."""
    unit = f" {sig.unit}" if sig.unit else ""
    lo, hi = (0.0, max(abs(sig.lo), abs(sig.hi))) if of_abs else (sig.lo, sig.hi)
    return f"{_target_text(sig.name, of_abs)} ranges over [{lo:g}, {hi:g}]{unit}"


def _signal_first(cmp):
    """An ordering comparison of a signal (or abs of one) and a literal as
    (signal node, literal, op) with the signal on the left (`-30 > theta_G`
    is `theta_G < -30`); None for any other shape."""
    if isinstance(cmp.left, (Name, Abs)) and isinstance(cmp.right, Num):
        return cmp.left, cmp.right.value, cmp.op
    if isinstance(cmp.right, (Name, Abs)) and isinstance(cmp.left, Num):
        return cmp.right, cmp.left.value, _MIRROR[cmp.op]
    return None


def always_holds(tree, signals: dict) -> str | None:
    """A reason the guard is true whatever the sensors say, or None.

    Decides the common cases only: the constant true, a comparison every
    value in a signal's range satisfies (t_state >= 0), an 'or' with such a
    part and an 'and' of nothing else."""
    if isinstance(tree, Const):
        return "it is the constant true" if tree.value else None
    if isinstance(tree, BoolOp):
        reasons = [always_holds(a, signals) for a in tree.args]
        if tree.op == "or":
            return next((r for r in reasons if r), None)
        return "; ".join(reasons) if all(reasons) else None
    if not isinstance(tree, Cmp) or tree.op in ("==", "!="):
        return None
    oriented = _signal_first(tree)
    if oriented is None:
        return None
    target, lit, op = oriented
    name = target.arg.name if isinstance(target, Abs) else target.name
    sig = signals.get(name)
    if sig is None or sig.kind != "num":
        return None
    lo, hi = sig.lo * sig.scale, sig.hi * sig.scale
    if isinstance(target, Abs):
        lo, hi = 0.0, max(abs(lo), abs(hi))
    holds = {"<": hi < lit, "<=": hi <= lit, ">": lo > lit, ">=": lo >= lit}[op]
    if not holds:
        return None
    return f"{_range_text(sig, isinstance(target, Abs))}, all of it {op} {lit / sig.scale:g}"
