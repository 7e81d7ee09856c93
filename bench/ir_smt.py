"""Equivalence of two straight-line or branching (loop-free) LLVM IR
functions of scalar arguments, proven with z3 over every argument value.

bench/mutate_firmware.py uses it for a mutant inside a pure helper
(clamp32, cap_for, ...): clang compiles the helper, original and mutant,
behind an extern "C" wrapper, and `prove(ir_a, ir_b)` either proves that for
every input on which the original is defined (no poison returned, no
division by zero or INT_MIN / -1 on the path taken) the mutant is defined
too and returns the same value, or gives a counterexample, or declines
(an instruction or call it does not model, a loop, a solver time-out).
Only declining or a counterexample leave the mutant a survivor.

The semantics are LLVM's for the instructions modelled: two's complement
bit vectors, nsw / nuw / exact results poison when violated, select
poison only through the operand it picks, IEEE binary32/64 with
round-to-nearest-even, fptosi poison outside the integer's range.
"""
from __future__ import annotations

import re

try:
    import z3
except ImportError:  # the bench extra; without it nothing is proven this way
    z3 = None

_DEFINE = re.compile(r"^define [^@]*?(i\d+|float|double|void) @(\w+)\((.*)\{$")
_ASSIGN = re.compile(r"^\s*(%[\w.]+) = (.*)$")
_LABEL = re.compile(r"^([\w.]+):")
# a call of an integer min / max / abs intrinsic (the only calls modelled)
_INTRINSIC = re.compile(r"(?:(?:\w+|addrspace\(\d+\)) )*(i\d+|float|double) (?:addrspace\(\d+\) )?"
                        r"@llvm\.(smin|smax|umin|umax|abs|fabs|copysign|floor|ceil|trunc|round|rint)\.(?:i\d+|f32|f64)\((.*)\)")
# the float ones: IEEE operations on one operand, each a z3 rounding of it
_FLOAT_UNARY = {"floor": "RTN", "ceil": "RTP", "trunc": "RTZ", "round": "RNA", "rint": "RNE"}


class Unsupported(Exception):
    """The IR uses something prove() does not model: nothing is proven."""


def _functions(ir: str) -> dict:
    """{name: (return type, [(arg type, arg name)], [body lines])}"""
    out, cur = {}, None
    for line in ir.split("\n"):
        m = _DEFINE.match(line)
        if m:
            args, depth, tail = [], 1, m.group(3)
            for end, ch in enumerate(tail):  # the argument list ends at its own ")"
                depth += {"(": 1, ")": -1}.get(ch, 0)
                if depth == 0:
                    break
            for a in filter(None, (x.strip() for x in _split_top(tail[:end]))):
                toks = a.split()
                args.append((toks[0], toks[-1], a))
            cur = (m.group(1), args, [])
            out[m.group(2)] = cur
        elif cur is not None:
            if line.startswith("}"):
                cur = None
            else:
                # metadata (TBAA, loop hints) says nothing the proof uses
                cur[2].append(re.sub(r", *![\w.]+ !\d+", "", line.split(";")[0]).rstrip())
    return out


def _split_top(s: str):
    """Split s at commas outside brackets."""
    depth, start = 0, 0
    for i, ch in enumerate(s):
        if ch in "([{<":
            depth += 1
        elif ch in ")]}>":
            depth -= 1
        elif ch == "," and depth == 0:
            yield s[start:i]
            start = i + 1
    yield s[start:]


def _sort(t: str):
    if t.startswith("i"):
        return z3.BitVecSort(int(t[1:]))
    return {"float": z3.Float32(), "double": z3.Float64(), "half": z3.Float16()}[t]




class _Fn:
    """One function's values as z3 terms over shared argument variables."""

    def __init__(self, fn, args, memory=None):
        self.ret_type, params, body = fn
        self.val, self.poison = {}, {}
        for (t, name, _), v in zip(params, args):
            self.val[name], self.poison[name] = v, z3.BoolVal(False)
        self.ub = z3.BoolVal(False)
        # memory: {pointer argument's index: z3 array of bytes}, one per
        # object an argument points to (distinct objects: no aliasing), as
        # it is at the block's end; a pointer is ("ptr", index, byte offset)
        self.mem_end, self.mem = {}, dict(memory or {})
        self.mem_rets = []  # (reach condition, memory) at each ret void
        # blocks: label -> [instruction lines]; the entry block is unnamed
        # clang numbers the arguments %0..%n-1 and then the entry block %n
        self.blocks, order, label = {}, [], str(len(params))
        for line in body:
            if not line.strip():
                continue
            m = _LABEL.match(line)
            if m:
                label = m.group(1)
                continue
            if label not in self.blocks:
                self.blocks[label] = []
                order.append(label)
            self.blocks[label].append(line.strip())
        self.order = order
        self.reach = {order[0]: z3.BoolVal(True)}
        self.edges = {}   # (from, to) -> condition
        self.rets = []    # (reach condition, value, poison)
        for lab in order:
            if lab not in self.reach:
                raise Unsupported(f"block {lab} reached before its predecessors (a loop?)")
            if lab != order[0]:
                self.mem = self._merged_memory(lab)
            for ins in self.blocks[lab]:
                self._step(lab, ins)
            self.mem_end[lab] = self.mem

    def _merged_memory(self, lab):
        mem = None
        for (frm, to), c in self.edges.items():
            if to != lab:
                continue
            m = self.mem_end[frm]
            mem = dict(m) if mem is None else {k: z3.If(c, m[k], mem[k]) for k in m}
        return mem

    # ---- operands
    def _op(self, t: str, tok: str):
        tok = tok.strip()
        if t == "ptr" and tok == "null":
            raise Unsupported("null")
        if tok.startswith("%"):
            if tok not in self.val:
                raise Unsupported(f"{tok} used before it is defined (a loop?)")
            return self.val[tok], self.poison[tok]
        if tok in ("true", "false"):
            return z3.BoolVal(tok == "true"), z3.BoolVal(False)
        if tok == "poison":
            return (z3.BitVecVal(0, int(t[1:])) if t.startswith("i") else z3.FPVal(0, _sort(t))), z3.BoolVal(True)
        if t.startswith("i") and re.fullmatch(r"-?\d+", tok):
            if t == "i1":
                return z3.BoolVal(tok != "0"), z3.BoolVal(False)
            return z3.BitVecVal(int(tok), int(t[1:])), z3.BoolVal(False)
        if t in ("float", "double") and re.fullmatch(r"0x[0-9A-Fa-f]+", tok):
            # LLVM writes float constants as the double's bits
            bits = int(tok, 16)
            d = z3.fpBVToFP(z3.BitVecVal(bits, 64), z3.Float64())
            return (z3.simplify(z3.fpFPToFP(z3.RNE(), d, z3.Float32())) if t == "float" else d), z3.BoolVal(False)
        if t in ("float", "double") and re.fullmatch(r"-?\d+(\.\d+)?(e[+-]?\d+)?", tok):
            return z3.FPVal(float(tok), _sort(t)), z3.BoolVal(False)
        raise Unsupported(f"operand {tok} of type {t}")

    def _ptr(self, tok):
        v, _ = self._op("ptr", tok)
        if not (isinstance(v, tuple) and v[0] == "ptr"):
            raise Unsupported(f"pointer {tok}")
        return v

    def _bits(self, t, v):
        if t in ("float", "double"):
            return z3.fpToIEEEBV(v)
        if t == "i1":
            return z3.If(v, z3.BitVecVal(1, 8), z3.BitVecVal(0, 8))
        if not t.startswith("i") or int(t[1:]) % 8:
            raise Unsupported(f"memory of type {t}")
        return v

    def _store(self, lab, ptr, bits):
        _, base, off = ptr
        arr = self.mem[base]
        for k in range(bits.size() // 8):
            arr = z3.Store(arr, off + k, z3.Extract(8 * k + 7, 8 * k, bits))  # little-endian (x86, AVR)
        self.mem[base] = z3.If(self.reach[lab], arr, self.mem[base])

    def _load(self, t, ptr):
        _, base, off = ptr
        width = {"float": 32, "double": 64, "i1": 8}.get(t) or int(t[1:])
        if width % 8:
            raise Unsupported(f"load of {t}")
        byts = [z3.Select(self.mem[base], off + k) for k in range(width // 8)]
        bits = byts[0] if len(byts) == 1 else z3.Concat(*reversed(byts))
        if t in ("float", "double"):
            return z3.fpBVToFP(bits, _sort(t))
        return z3.Extract(0, 0, bits) == 1 if t == "i1" else bits

    def _set(self, name, v, p):
        self.val[name], self.poison[name] = v, p

    def _ub(self, lab, cond):
        self.ub = z3.Or(self.ub, z3.And(self.reach[lab], cond))

    def _step(self, lab, ins):
        if ins == "ret void":
            self.mem_rets.append((self.reach[lab], dict(self.mem)))
            return
        if ins.startswith("store "):
            m = re.match(r"store (?:volatile )?(\S+) ([^,]+), ptr ([^,]+)(?:, align \d+)?$", ins)
            if not m:
                raise Unsupported(ins)
            t, tok, ptok = m.groups()
            v, pv = self._op(t, tok)
            self._ub(lab, pv)  # a poison stored: the source's undefined behaviour (signed overflow)
            self._store(lab, self._ptr(ptok), self._bits(t, v))
            return
        if ins.startswith("ret "):
            t, *rest = ins[4:].split(None, 1)
            v, p = self._op(t, rest[0])
            self.rets.append((self.reach[lab], v, p))
            return
        if ins.startswith("br "):
            parts = [x.strip() for x in ins[3:].split(",")]
            if len(parts) == 1:
                self._edge(lab, parts[0].split()[-1][1:], z3.BoolVal(True))
            else:
                c, pc = self._op("i1", parts[0].split()[1])
                self._ub(lab, pc)  # a branch on poison is undefined behaviour
                self._edge(lab, parts[1].split()[-1][1:], c)
                self._edge(lab, parts[2].split()[-1][1:], z3.Not(c))
            return
        m = _ASSIGN.match(ins)
        if not m:
            raise Unsupported(ins)
        name, rhs = m.group(1), m.group(2)
        rhs = re.sub(r"^tail call |^call ", "call ", rhs)
        op, rest = rhs.split(None, 1)
        flags = set()
        while True:
            f, _, tail = rest.partition(" ")
            if f in ("nsw", "nuw", "exact", "disjoint", "nnan", "ninf", "nsz", "arcp", "contract", "afn",
                     "reassoc", "fast", "samesign", "nneg"):
                flags.add(f)
                rest = tail
            else:
                break
        if flags & {"nnan", "ninf", "nsz", "arcp", "contract", "afn", "reassoc", "fast", "samesign"}:
            raise Unsupported(f"flags {flags}")
        if op in ("add", "sub", "mul", "sdiv", "udiv", "srem", "urem", "shl", "lshr", "ashr", "and", "or", "xor"):
            t, a, b = self._typed2(rest)
            (x, px), (y, py) = self._op(t, a), self._op(t, b)
            if t == "i1":
                raise Unsupported("i1 arithmetic")
            w = int(t[1:])
            p = z3.Or(px, py)
            if op == "add":
                r = x + y
                if "nsw" in flags:
                    p = z3.Or(p, z3.Not(z3.BVAddNoOverflow(x, y, True)), z3.Not(z3.BVAddNoUnderflow(x, y)))
                if "nuw" in flags:
                    p = z3.Or(p, z3.Not(z3.BVAddNoOverflow(x, y, False)))
            elif op == "sub":
                r = x - y
                if "nsw" in flags:
                    p = z3.Or(p, z3.Not(z3.BVSubNoOverflow(x, y)), z3.Not(z3.BVSubNoUnderflow(x, y, True)))
                if "nuw" in flags:
                    p = z3.Or(p, z3.Not(z3.BVSubNoUnderflow(x, y, False)))
            elif op == "mul":
                r = x * y
                if "nsw" in flags:
                    p = z3.Or(p, z3.Not(z3.BVMulNoOverflow(x, y, True)), z3.Not(z3.BVMulNoUnderflow(x, y)))
                if "nuw" in flags:
                    p = z3.Or(p, z3.Not(z3.BVMulNoOverflow(x, y, False)))
            elif op in ("sdiv", "srem"):
                self._ub(lab, z3.Or(py, y == 0, z3.And(x == z3.BitVecVal(1 << (w - 1), w), y == -1)))
                r = x / y if op == "sdiv" else z3.SRem(x, y)
                if "exact" in flags:
                    p = z3.Or(p, z3.SRem(x, y) != 0)
            elif op in ("udiv", "urem"):
                self._ub(lab, z3.Or(py, y == 0))
                r = z3.UDiv(x, y) if op == "udiv" else z3.URem(x, y)
                if "exact" in flags:
                    p = z3.Or(p, z3.URem(x, y) != 0)
            elif op in ("shl", "lshr", "ashr"):
                p = z3.Or(p, z3.UGE(y, w))
                r = x << y if op == "shl" else z3.LShR(x, y) if op == "lshr" else x >> y
                if "exact" in flags:
                    p = z3.Or(p, (z3.LShR(x, y) << y if op == "lshr" else (x >> y) << y) != x)
                if "nsw" in flags:
                    p = z3.Or(p, (r >> y) != x)
                if "nuw" in flags:
                    p = z3.Or(p, z3.LShR(r, y) != x)
            else:
                r = x & y if op == "and" else x | y if op == "or" else x ^ y
                if "disjoint" in flags:
                    p = z3.Or(p, (x & y) != 0)
            self._set(name, r, p)
        elif op in ("fadd", "fsub", "fmul", "fdiv"):
            t, a, b = self._typed2(rest)
            (x, px), (y, py) = self._op(t, a), self._op(t, b)
            r = {"fadd": z3.fpAdd, "fsub": z3.fpSub, "fmul": z3.fpMul, "fdiv": z3.fpDiv}[op](z3.RNE(), x, y)
            self._set(name, r, z3.Or(px, py))
        elif op == "fneg":
            t, tok = rest.split(None, 1)
            x, px = self._op(t, tok)
            self._set(name, z3.fpNeg(x), px)
        elif op == "icmp":
            pred, rest2 = rest.split(None, 1)
            t, a, b = self._typed2(rest2)
            (x, px), (y, py) = self._op(t, a), self._op(t, b)
            if t == "i1":
                raise Unsupported("i1 compare")
            r = {"eq": x == y, "ne": x != y, "slt": x < y, "sle": x <= y, "sgt": x > y, "sge": x >= y,
                 "ult": z3.ULT(x, y), "ule": z3.ULE(x, y), "ugt": z3.UGT(x, y), "uge": z3.UGE(x, y)}[pred]
            self._set(name, r, z3.Or(px, py))
        elif op == "fcmp":
            pred, rest2 = rest.split(None, 1)
            t, a, b = self._typed2(rest2)
            (x, px), (y, py) = self._op(t, a), self._op(t, b)
            uno = z3.Or(z3.fpIsNaN(x), z3.fpIsNaN(y))
            base = {"oeq": z3.fpEQ(x, y), "ogt": z3.fpGT(x, y), "oge": z3.fpGEQ(x, y), "olt": z3.fpLT(x, y),
                    "ole": z3.fpLEQ(x, y), "one": z3.And(z3.Not(z3.fpEQ(x, y)), z3.Not(uno)), "ord": z3.Not(uno)}
            if pred in base:
                r = z3.And(z3.Not(uno), base[pred])
            elif pred == "uno":
                r = uno
            elif pred in ("ueq", "ugt", "uge", "ult", "ule", "une"):
                r = z3.Or(uno, base["o" + pred[1:]] if pred != "une" else z3.Not(z3.fpEQ(x, y)))
            elif pred in ("true", "false"):
                r = z3.BoolVal(pred == "true")
            else:
                raise Unsupported(pred)
            self._set(name, r, z3.Or(px, py))
        elif op == "load":
            m2 = re.match(r"(\S+), ptr ([^,]+)(?:, align \d+)?$", rest)
            if not m2:
                raise Unsupported(ins)
            self._set(name, self._load(m2.group(1), self._ptr(m2.group(2))), z3.BoolVal(False))
        elif op == "getelementptr":
            for f in ("inbounds", "nuw", "nusw"):
                rest = rest[len(f) + 1:] if rest.startswith(f + " ") else rest
            parts = [x.strip() for x in _split_top(rest)]
            elem, (pt, ptok), idx = parts[0], parts[1].split(None, 1), [x.split(None, 1) for x in parts[2:]]
            if pt != "ptr":
                raise Unsupported(ins)
            kind, base, off = self._ptr(ptok)
            sizes = []
            m2 = re.fullmatch(r"i(\d+)", elem)
            m3 = re.fullmatch(r"\[(\d+) x i(\d+)\]", elem)
            if m2 and len(idx) == 1 and int(m2.group(1)) % 8 == 0:
                sizes = [int(m2.group(1)) // 8]
            elif m3 and len(idx) == 2 and int(m3.group(2)) % 8 == 0:
                sizes = [int(m3.group(1)) * int(m3.group(2)) // 8, int(m3.group(2)) // 8]
            else:
                raise Unsupported(f"getelementptr {elem}")
            for (it, itok), size in zip(idx, sizes):
                x, px = self._op(it, itok)
                self._ub(lab, px)
                x = z3.SignExt(64 - x.size(), x) if x.size() < 64 else x
                off = off + x * size
            self._set(name, (kind, base, off), z3.BoolVal(False))
        elif op == "select":
            parts = [x.strip() for x in _split_top(rest)]
            c, pc = self._op("i1", parts[0].split()[1])
            t1, a = parts[1].split(None, 1)
            t2, b = parts[2].split(None, 1)
            (x, px), (y, py) = self._op(t1, a), self._op(t2, b)
            self._set(name, self._if(c, x, y), z3.Or(pc, z3.If(c, px, py)))
        elif op in ("sext", "zext", "trunc", "fptosi", "fptoui", "sitofp", "uitofp", "fpext", "fptrunc", "bitcast"):
            m2 = re.match(r"(\S+) (\S+) to (\S+)$", rest)
            if not m2:
                raise Unsupported(ins)
            ft, tok, tt = m2.groups()
            x, px = self._op(ft, tok)
            if "nneg" in flags:
                px = z3.Or(px, x < 0)
            r, p = self._cast(op, ft, tt, x, px)
            if op == "trunc" and flags & {"nuw", "nsw"} and tt != "i1":
                back = z3.ZeroExt(x.size() - r.size(), r) if "nuw" in flags else z3.SignExt(x.size() - r.size(), r)
                p = z3.Or(p, back != x)
            self._set(name, r, p)
        elif op == "freeze":
            t, tok = rest.split(None, 1)
            x, px = self._op(t, tok)
            # a frozen poison is some fixed value: an unknown one
            fresh = z3.FreshConst(_sort(t)) if t != "i1" else z3.FreshBool()
            self._set(name, z3.If(px, fresh, x), z3.BoolVal(False))
        elif op == "phi":
            t, rest2 = rest.split(None, 1)
            inc = re.findall(r"\[\s*([^,\]]+),\s*%([\w.]+)\s*\]", rest2)
            v = p = None
            for tok, pred in inc:
                c = self.edges.get((pred, lab))
                if c is None:
                    raise Unsupported(f"phi from {pred} before it branches here (a loop?)")
                x, px = self._op(t, tok)
                v = x if v is None else self._if(c, x, v)
                p = px if p is None else z3.If(c, px, p)
            self._set(name, v, p)
        elif op == "call" and re.match(r"void @llvm\.lifetime\.", rest):
            return
        elif op == "call" and re.match(r"void (?:addrspace\(\d+\) )?@llvm\.memset\.", rest):
            m2 = re.search(r"\(ptr (?:[\w()]+ )*(%[\w.]+), i8 (\S+), i(?:16|32|64) (\d+), i1 false\)", rest)
            if not m2:
                raise Unsupported(f"call {rest}")
            v, pv = self._op("i8", m2.group(2))
            self._ub(lab, pv)
            ptr = self._ptr(m2.group(1))
            for k in range(int(m2.group(3))):
                self._store(lab, ("ptr", ptr[1], ptr[2] + k), v)
        elif op == "call":
            m2 = _INTRINSIC.match(rest)
            if not m2:
                raise Unsupported(f"call {rest}")
            t, fn, args = m2.groups()
            ops = [a.strip().split(None, 1) for a in _split_top(args)]
            (x, px) = self._op(ops[0][0].split()[0], ops[0][1].split()[-1])
            if fn == "fabs":
                r, p = z3.fpAbs(x), px
            elif fn == "copysign":
                (y, py) = self._op(ops[1][0].split()[0], ops[1][1].split()[-1])
                # a NaN's sign bit is not pinned in z3: an unknown result then
                signed = z3.If(z3.fpIsNegative(y), z3.fpNeg(z3.fpAbs(x)), z3.fpAbs(x))
                r, p = z3.If(z3.fpIsNaN(y), z3.FreshConst(x.sort()), signed), z3.Or(px, py)
            elif fn in _FLOAT_UNARY:
                r, p = z3.fpRoundToIntegral(getattr(z3, _FLOAT_UNARY[fn])(), x), px
            elif fn == "abs":
                r, p = z3.If(x < 0, -x, x), px
                poison_min = ops[1][1].split()[-1] == "true"
                if poison_min:
                    p = z3.Or(p, x == z3.BitVecVal(1 << (int(t[1:]) - 1), int(t[1:])))
            else:
                (y, py) = self._op(ops[1][0].split()[0], ops[1][1].split()[-1])
                r = {"smin": z3.If(x < y, x, y), "smax": z3.If(x > y, x, y),
                     "umin": z3.If(z3.ULT(x, y), x, y), "umax": z3.If(z3.UGT(x, y), x, y)}[fn]
                p = z3.Or(px, py)
            self._set(name, r, p)
        else:
            raise Unsupported(op)

    @staticmethod
    def _if(c, x, y):
        if isinstance(x, tuple) or isinstance(y, tuple):
            if not (isinstance(x, tuple) and isinstance(y, tuple) and x[1] == y[1]):
                raise Unsupported("a pointer into one of two objects")
            return ("ptr", x[1], z3.If(c, x[2], y[2]))
        return z3.If(c, x, y)

    def _typed2(self, rest):
        t, rest = rest.split(None, 1)
        a, b = [x.strip() for x in _split_top(rest)]
        return t, a, b

    def _cast(self, op, ft, tt, x, px):
        if op in ("sext", "zext", "trunc"):
            if ft == "i1":
                w = int(tt[1:])
                one = z3.BitVecVal(1, w) if op == "zext" else z3.BitVecVal(-1, w)
                return z3.If(x, one, z3.BitVecVal(0, w)), px
            fw, tw = int(ft[1:]), int(tt[1:])
            if tt == "i1":
                return z3.Extract(0, 0, x) == 1, px
            if op == "sext":
                return z3.SignExt(tw - fw, x), px
            if op == "zext":
                return z3.ZeroExt(tw - fw, x), px
            return z3.Extract(tw - 1, 0, x), px
        if op in ("fptosi", "fptoui"):
            w = int(tt[1:])
            signed = op == "fptosi"
            r = z3.fpToSBV(z3.RTZ(), x, z3.BitVecSort(w)) if signed else z3.fpToUBV(z3.RTZ(), x, z3.BitVecSort(w))
            t = z3.fpRoundToIntegral(z3.RTZ(), x)
            lo = -(2 ** (w - 1)) if signed else 0
            hi = 2 ** (w - 1) - 1 if signed else 2 ** w - 1
            srt = x.sort()
            out = z3.Or(z3.fpIsNaN(x), z3.fpIsInf(x), z3.fpLT(t, z3.FPVal(lo, srt)), z3.fpGT(t, z3.FPVal(hi, srt)))
            return r, z3.Or(px, out)
        if op in ("sitofp", "uitofp"):
            srt = _sort(tt)
            return (z3.fpSignedToFP(z3.RNE(), x, srt) if op == "sitofp" else z3.fpUnsignedToFP(z3.RNE(), x, srt)), px
        if op in ("fpext", "fptrunc"):
            return z3.fpFPToFP(z3.RNE(), x, _sort(tt)), px
        if op == "bitcast":
            if ft.startswith("i") and tt in ("float", "double"):
                return z3.fpBVToFP(x, _sort(tt)), px
            if tt.startswith("i") and ft in ("float", "double"):
                # NaN's bits are not unique in z3: pin them to the canonical one
                return z3.fpToIEEEBV(x), px
        raise Unsupported(f"{op} {ft} to {tt}")

    def _edge(self, frm, to, cond):
        c = z3.And(self.reach[frm], cond)
        self.edges[(frm, to)] = c
        self.reach[to] = z3.Or(self.reach[to], c) if to in self.reach else c
        if to in self.order and self.order.index(to) <= self.order.index(frm):
            raise Unsupported("a loop")

    def result(self):
        if self.ret_type == "void":
            if not self.mem_rets:
                raise Unsupported("no return")
            mem = None
            for c, m in self.mem_rets:
                mem = dict(m) if mem is None else {k: z3.If(c, m[k], mem[k]) for k in m}
            return mem, z3.BoolVal(False), self.ub
        if not self.rets:
            raise Unsupported("no return")
        v = p = None
        for c, x, px in self.rets:
            v = x if v is None else z3.If(c, x, v)
            p = px if p is None else z3.If(c, px, p)
        return v, p, self.ub


def _post_order(roots):
    seen, out = set(), []
    stack = [(t, False) for t in reversed(roots)]
    while stack:
        t, done = stack.pop()
        if done:
            out.append(t)
            continue
        if t.get_id() in seen:
            continue
        seen.add(t.get_id())
        stack.append((t, True))
        stack.extend((c, False) for c in reversed(t.children()))
    return out


def _sweep(roots_a, roots_b, budget_ms: int, calls: int = 300, seconds: float = 60.0):
    """roots_b with each of its terms that z3 proves equal to one of
    roots_a's, on every input, replaced by it, smallest first (the terms
    where the two functions part, such as a clamp's two forms of one value):
    what follows them is then the same term in both, which the final query
    need not bit-blast twice (a float multiply of each, a division). A
    replacement is an equality proven outright, so the final query's answer
    is the same with or without it. Bounded: `calls` solver calls of at
    most budget_ms each, `seconds` in all."""
    import time
    t_end = time.monotonic() + seconds

    def only(roots, other_ids):
        return [t for t in _post_order(roots) if t.get_id() not in other_ids and not z3.is_bool(t)
                and not z3.is_array(t) and t.num_args() > 0]
    unmatched = set()
    while calls > 0 and time.monotonic() < t_end:
        ids_a = {t.get_id() for t in _post_order(roots_a)}
        ids_b = {t.get_id() for t in _post_order(roots_b)}
        a_only = only(roots_a, ids_b)
        b_only = [t for t in only(roots_b, ids_a) if t.get_id() not in unmatched]
        if not b_only:
            break
        tb, found = b_only[0], False
        for ta in a_only:
            if ta.sort() != tb.sort() or calls <= 0 or time.monotonic() >= t_end:
                continue
            calls -= 1
            s = z3.Solver()
            s.set("timeout", budget_ms)
            s.add(ta != tb if not z3.is_fp(ta) else z3.Not(z3.fpToIEEEBV(ta) == z3.fpToIEEEBV(tb)))
            if s.check() == z3.unsat:
                roots_b = [z3.substitute(r, (tb, ta)) for r in roots_b]
                found = True
                break
        if not found:
            unmatched.add(tb.get_id())  # the mutant's own term (no counterpart): the ones after it may match
    return roots_b


def prove(ir_a: str, ir_b: str, name: str, timeout_ms: int = 60000):
    """("proven", None), ("differs", counterexample text) or ("declined",
    reason): is function `name` of ir_b equivalent to ir_a's (see the module
    docstring)?"""
    if z3 is None:
        return "declined", "z3 is not installed (the bench extra)"
    try:
        fa, fb = _functions(ir_a).get(name), _functions(ir_b).get(name)
        if fa is None or fb is None:
            return "declined", f"no function {name}"
        if fa[0] != fb[0] or [a[0] for a in fa[1]] != [a[0] for a in fb[1]]:
            return "declined", "the signatures differ"
        args, memory, objects = [], {}, []
        for i, (t, _, attrs) in enumerate(fa[1]):
            if t == "ptr":
                # each pointer argument its own object, of any contents
                memory[i] = z3.Array(f"mem{i}", z3.BitVecSort(64), z3.BitVecSort(8))
                args.append(("ptr", i, z3.BitVecVal(0, 64)))
                size = re.search(r"dereferenceable\((\d+)\)", attrs)
                if not size:
                    return "declined", f"argument {i} points to an object of unknown size"
                objects.append((i, int(size.group(1))))
            else:
                args.append(z3.Const(f"arg{i}", _sort(t)) if t != "i1" else z3.Bool(f"arg{i}"))
        va, pa, ua = _Fn(fa, args, memory).result()
        vb, pb, ub = _Fn(fb, args, memory).result()
    except (Unsupported, KeyError, ValueError, IndexError) as e:
        return "declined", str(e) or type(e).__name__
    if isinstance(va, dict):
        keys = sorted(va)
        swept = _sweep([va[k] for k in keys] + [pa, ua], [vb[k] for k in keys] + [pb, ub], 5000)
        vb, (pb, ub) = dict(zip(keys, swept[:len(keys)])), swept[len(keys):]
    s = z3.Solver()
    s.set("timeout", timeout_ms)
    if isinstance(va, dict):  # a void function: every byte of every object it was given, afterwards
        same = z3.And([z3.Select(va[i], k) == z3.Select(vb[i], k) for i, size in objects for k in range(size)])
    elif z3.is_fp(va):  # the same bits, any NaN for a NaN
        same = z3.Or(z3.And(z3.fpIsNaN(va), z3.fpIsNaN(vb)), z3.fpToIEEEBV(va) == z3.fpToIEEEBV(vb))
    else:
        same = vb == va
    s.add(z3.Not(ua), z3.Not(pa), z3.Or(ub, pb, z3.Not(same)))
    r = s.check()
    if r == z3.unsat:
        return "proven", None
    if r == z3.sat:
        m = s.model()
        def show(x):
            v = m.eval(x, model_completion=True)
            return str(v.as_signed_long()) if z3.is_bv_value(v) else str(v)
        return "differs", ", ".join(f"{x} = {show(x)}" for x in args if not isinstance(x, tuple)) or "some memory"
    return "declined", f"solver: {s.reason_unknown()}"
