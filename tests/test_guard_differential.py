"""Every guard shape through both evaluators, boundaries included (issue 26).

Hypothesis builds guards as small trees of its own (every numeric signal,
abs(), every comparison, the literal on either side, named constants inlined
and tunable, signal against signal, bare booleans, true/false, modes, not,
and, or, parentheses), prints them as spec text and compiles them with
guards.compile_guard. Each batch of guards is lowered to C++ (the firmware's
generated Signals and abs32, -Wall -Wextra -Werror), compiled once into a
shared library cached by content hash, and evaluated natively on the same
inputs as guards.evaluate. Inputs put each signal exactly at, one count
below and one count above every threshold, as the test itself rounds it to
native units (decimal arithmetic, to nearest): a third evaluator, over the
trees drawn here, says what each guard must return. Literals are drawn with
a fractional native part of +-0.4 or +-0.6, where rounding and truncation
give different thresholds.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import re
import subprocess
from decimal import ROUND_HALF_EVEN, Decimal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from toolchains import require_tool
from w2r.codegen import guards, load_spec
from w2r.codegen.render import render_all
from w2r.codegen.validate import make_signals
from w2r.hil.build import _compiler_stamp, shared_cache

ROOT = Path(__file__).resolve().parents[1]
MODES = ["stop", "walk", "roll"]
FLAGS = ["-std=c++11", "-Wall", "-Wextra", "-Werror", "-O0", "-shared", "-fPIC"]

# One input vector, as the C++ side reads it (int32 each).
SLOTS = ("theta_G", "omega_G", "front_deg", "rear_deg", "front_reached", "rear_reached",
         "t_state", "mode", "rolling_back", "c0", "c1", "c2", "k0", "k1")


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """gait.yaml's generated headers (Signals), its counters and abs32 as the
    tables file defines it (taken from the rendered text, not retyped)."""
    model = load_spec(str(ROOT / "gait.yaml"))
    files, _, _ = render_all(model, "gait.yaml")
    out = tmp_path_factory.mktemp("guardgen")
    for name in ("w2r_config.h", "w2r_gait.h", "w2r_protocol.h"):
        (out / name).write_text(files[name])
    abs32 = re.search(r"^inline int32_t abs32\(.*$", files["w2r_tables.cpp"], re.M).group(0)
    counters = list(model.counters)
    assert len(counters) == 3, "SLOTS holds three counters"
    return out, abs32, counters


def signals_for(counters):
    return make_signals(None, None, counters, 40.0)


CONSTANTS = {
    # inlined (no slot) and tunable (slot: read from s.k at run time)
    "lean": guards.Constant("lean", -12.346, None),
    "hold": guards.Constant("hold", 0.2506, None),
    "k_lean": guards.Constant("k_lean", -20.0, 0),
    "k_hold": guards.Constant("k_hold", 1.5, 1),
}
NUM_SIGNALS = ("theta_G", "omega_G", "front_deg", "rear_deg", "t_state", "c0", "c1", "c2")
OPS = ("<", "<=", ">", ">=", "==", "!=")
FLIP = {"<": ">", "<=": ">=", ">": "<", ">=": "<=", "==": "==", "!=": "!="}


def expected_native(text: str, scale: int) -> int:
    """The native threshold the spec's author gets: nearest count, by decimal
    arithmetic on the literal as written (independent of guards.py)."""
    return int((Decimal(text) * scale).quantize(Decimal(1), rounding=ROUND_HALF_EVEN))


# --- the drawn trees -------------------------------------------------------
# ("lit", sig, absflag, op, literal text or constant name, literal_left)
# ("sig2", a, absa, op, b, absb) ("bool", name) ("const", True/False)
# ("mode", op, mode, literal_left) ("not", t) ("and"/"or", [t, ...])

def _scale_and_type(sig):
    return (sig.scale, sig.ctype[1], sig.ctype[2])


@st.composite
def literal(draw, sig):
    """A literal in physical units whose native value is n +- 0.4 or 0.6."""
    scale, tlo, thi = _scale_and_type(sig)
    lo = max(tlo + 2, -10 ** 6 if scale > 1 else tlo + 2)
    hi = min(thi - 2, 10 ** 6 if scale > 1 else thi - 2)
    n = draw(st.integers(int(lo), int(hi)))
    frac = draw(st.sampled_from(["0", "0.4", "0.6", "-0.4", "-0.6"]))
    native = Decimal(n) + Decimal(frac)
    if not tlo + 1 < native < thi - 1:
        native = Decimal(n)
    phys = native / scale
    return format(phys, "f")


def lit_text(value: str) -> str:
    return value  # '-' NUMBER is the grammar's negative literal


@st.composite
def atom(draw, sigs):
    kind = draw(st.sampled_from(["lit", "lit", "lit", "const", "sig2", "bool", "true", "mode"]))
    if kind in ("lit", "const"):
        name = draw(st.sampled_from(NUM_SIGNALS))
        s = sigs[name]
        absf = draw(st.booleans())
        op = draw(st.sampled_from(OPS))
        if kind == "const":
            choices = ["lean", "k_lean"] if s.unit == "deg" else ["hold", "k_hold"] if s.unit == "s" else None
            if choices is None:
                kind = "lit"
            else:
                return ("lit", name, absf, op, draw(st.sampled_from(choices)), draw(st.booleans()))
        return ("lit", name, absf, op, draw(literal(s)), draw(st.booleans()))
    if kind == "sig2":
        a, b = draw(st.sampled_from([("theta_G", "front_deg"), ("front_deg", "rear_deg"), ("rear_deg", "theta_G"),
                                     ("c0", "c1"), ("c2", "c0"), ("omega_G", "omega_G")]))
        if a == b:   # a signal against itself: only abs(x) against x compiles (and means something)
            absa = draw(st.booleans())
            return ("sig2", a, absa, draw(st.sampled_from(OPS)), b, not absa)
        return ("sig2", a, draw(st.booleans()), draw(st.sampled_from(OPS)), b, draw(st.booleans()))
    if kind == "bool":
        return ("bool", draw(st.sampled_from(["front_reached", "rear_reached", "rolling_back"])))
    if kind == "true":
        return ("const", draw(st.booleans()))
    return ("mode", draw(st.sampled_from(["==", "!="])), draw(st.sampled_from(MODES)), draw(st.booleans()))


def tree(sigs):
    return st.recursive(
        atom(sigs),
        lambda inner: st.one_of(
            st.tuples(st.just("not"), inner),
            st.tuples(st.sampled_from(["and", "or"]), st.lists(inner, min_size=2, max_size=3))),
        max_leaves=5)


def name_of(sig: str, counters) -> str:
    return counters[int(sig[1])] if re.fullmatch(r"c[0-9]", sig) else sig


def text_of(t, counters) -> str:
    k = t[0]
    if k == "lit":
        _, sig, absf, op, lit, left = t
        s = name_of(sig, counters)
        operand = f"abs({s})" if absf else s
        return f"{lit} {FLIP[op]} {operand}" if left else f"{operand} {op} {lit}"
    if k == "sig2":
        _, a, aa, op, b, ab = t
        a, b = name_of(a, counters), name_of(b, counters)
        return f"{'abs(%s)' % a if aa else a} {op} {'abs(%s)' % b if ab else b}"
    if k == "bool":
        return t[1]
    if k == "const":
        return "true" if t[1] else "false"
    if k == "mode":
        _, op, m, left = t
        return f"{m} {op} mode" if left else f"mode {op} {m}"
    if k == "not":
        return f"not ({text_of(t[1], counters)})"
    return "(" + f" {k} ".join(text_of(a, counters) for a in t[1]) + ")"


def threshold(t, sigs, counters):
    """The native threshold of a literal comparison, by this test's rounding."""
    _, sig, _, _, lit, _ = t
    s = sigs[name_of(sig, counters)]
    if lit in CONSTANTS:
        c = CONSTANTS[lit]
        if c.slot is not None:
            return ("k", c.slot)
        return expected_native(repr(c.value), s.scale)
    return expected_native(lit, s.scale)


def oracle(t, v, sigs, counters) -> bool:
    k = t[0]
    if k == "lit":
        _, sig, absf, op, _, _ = t
        x = abs(v[sig]) if absf else v[sig]
        thr = threshold(t, sigs, counters)
        thr = v["k%d" % thr[1]] if isinstance(thr, tuple) else thr
        return _cmp(op, x, thr)
    if k == "sig2":
        _, a, aa, op, b, ab = t
        return _cmp(op, abs(v[a]) if aa else v[a], abs(v[b]) if ab else v[b])
    if k == "bool":
        return bool(v[t[1]])
    if k == "const":
        return t[1]
    if k == "mode":
        return (v["mode"] == MODES.index(t[2])) == (t[1] == "==")
    if k == "not":
        return not oracle(t[1], v, sigs, counters)
    parts = [oracle(a, v, sigs, counters) for a in t[1]]
    return all(parts) if k == "and" else any(parts)


def _cmp(op, a, b):
    return {"<": a < b, "<=": a <= b, ">": a > b, ">=": a >= b, "==": a == b, "!=": a != b}[op]


def atoms(t):
    if t[0] in ("not",):
        yield from atoms(t[1])
    elif t[0] in ("and", "or"):
        for a in t[1]:
            yield from atoms(a)
    else:
        yield t


# --- inputs ----------------------------------------------------------------
def base_vector(rnd_vals):
    v = dict(zip(SLOTS, rnd_vals))
    v["front_reached"] &= 1
    v["rear_reached"] &= 1
    v["rolling_back"] &= 1
    v["mode"] %= 3
    for c in ("c0", "c1", "c2"):
        v[c] = (v[c] + 2 ** 15) % 2 ** 16 - 2 ** 15    # the counters are int16_t
    v["k0"], v["k1"] = -2000, 1500                      # the tunables' defaults, native
    return v


def boundary_vectors(t, base, sigs, counters):
    """Each signal at, one below and one above each threshold (both signs under abs)."""
    out = [dict(base)]
    for a in atoms(t):
        if a[0] == "lit":
            sig, absf = a[1], a[2]
            thr = threshold(a, sigs, counters)
            thr = base["k%d" % thr[1]] if isinstance(thr, tuple) else thr
            for d in (-1, 0, 1):
                for sign in ((1, -1) if absf else (1,)):
                    v = dict(base)
                    v[sig] = sign * (thr + d)
                    out.append(v)
        elif a[0] == "sig2":
            for d in (-1, 0, 1):
                v = dict(base)
                v[a[1]] = v[a[4]] + d if a[1] != a[4] else v[a[1]]
                out.append(v)
                w = dict(base)
                w[a[1]], w[a[4]] = -base[a[4]] + d, base[a[4]]
                out.append(w)
        elif a[0] == "mode":
            for m in range(3):
                v = dict(base)
                v["mode"] = m
                out.append(v)
        elif a[0] == "bool":
            for b in (0, 1):
                v = dict(base)
                v[a[1]] = b
                out.append(v)
    return out


def _in_type(v, sigs, counters):
    # a value the firmware's type can hold, and abs() cannot overflow
    for name in NUM_SIGNALS:
        lo, hi = sigs[name_of(name, counters)].ctype[1:]
        if not lo < v[name] <= hi:
            return False
    return True


def python_values(v, counters):
    vals = {s: v[s] for s in ("theta_G", "omega_G", "front_deg", "rear_deg", "t_state", "mode")}
    vals.update(front_reached=bool(v["front_reached"]), rear_reached=bool(v["rear_reached"]),
                rolling_back=bool(v["rolling_back"]), __k=[v["k0"], v["k1"]])
    for i, c in enumerate(counters):
        vals[c] = v["c%d" % i]
    return vals


# --- the native side -------------------------------------------------------
HARNESS = r"""
#include <stdint.h>
#include "w2r_config.h"
#include "w2r_gait.h"
using namespace w2r;
using namespace w2r::gait;
namespace {
%(abs32)s
%(guards)s
typedef bool (*G)(const Signals&);
const G GUARDS[] = { %(table)s };
}
extern "C" int w2r_guard_eval(int n, const int32_t* v, uint8_t* out) {
    for (int i = 0; i < n; ++i, v += %(stride)d) {
        Signals s = Signals();
        s.theta_G = v[1]; s.omega_G = v[2]; s.leg_deg[0] = v[3]; s.leg_deg[1] = v[4];
        s.reached[0] = v[5] != 0; s.reached[1] = v[6] != 0; s.t_state = v[7];
        s.mode = (uint8_t)v[8]; s.rolling_back = v[9] != 0;
        s.counters[0] = (int16_t)v[10]; s.counters[1] = (int16_t)v[11]; s.counters[2] = (int16_t)v[12];
        const int32_t k[2] = { v[13], v[14] };
        s.k = k;
        out[i] = GUARDS[v[0]](s) ? 1 : 0;
    }
    return n;
}
"""


def native_library(gen_dir: Path, abs32: str, cxx_list) -> ctypes.CDLL:
    """Compile the batch once; the library is cached under the suite's build
    cache by the hash of its source, headers, flags and compiler."""
    gxx = require_tool("g++")
    body = "\n".join(f"bool g{i}(const Signals&{' s' if 's.' in c else ''}) {{ return {c}; }}"
                     for i, c in enumerate(cxx_list))
    src = HARNESS % dict(abs32=abs32, guards=body, table=", ".join(f"g{i}" for i in range(len(cxx_list))),
                         stride=len(SLOTS) + 1)
    h = hashlib.sha256((_compiler_stamp() + " ".join(FLAGS)).encode())
    for name in ("w2r_config.h", "w2r_gait.h", "w2r_protocol.h"):
        h.update((gen_dir / name).read_bytes())
    h.update(src.encode())
    out = shared_cache() / "guard_differential" / (h.hexdigest()[:24] + ".so")
    if not out.is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        cpp = out.with_suffix(f".{os.getpid()}.cpp")
        cpp.write_text(src)
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        r = subprocess.run([gxx, *FLAGS, f"-I{gen_dir}", str(cpp), "-o", str(tmp)], capture_output=True, text=True)
        cpp.unlink()
        assert r.returncode == 0, r.stderr + "\n" + src
        os.replace(tmp, out)
    lib = ctypes.CDLL(str(out))
    lib.w2r_guard_eval.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_int32), ctypes.POINTER(ctypes.c_uint8)]
    return lib


def native_eval(lib, rows):
    flat = [x for idx, v in rows for x in [idx] + [v[s] for s in SLOTS]]
    arr = (ctypes.c_int32 * len(flat))(*flat)
    out = (ctypes.c_uint8 * len(rows))()
    assert lib.w2r_guard_eval(len(rows), arr, out) == len(rows)
    return [bool(b) for b in out]


def run_batch(generated, batch):
    gen_dir, abs32, counters = generated
    sigs = signals_for(counters)
    compiled, rows, texts = [], [], []
    for t, rnd in batch:
        text = text_of(t, counters)
        c = guards.compile_guard(text, sigs, MODES, CONSTANTS)
        # the lowered literals are this test's nearest counts, whatever side they stand
        for a, node in zip(list(atoms(t)), _lowered_atoms(c.tree)):
            if a[0] != "lit":
                continue
            lit = node.left if a[5] else node.right
            assert isinstance(lit, (guards.Num, guards.KRef)), f"{text!r}: the literal changed side in lowering"
            if isinstance(lit, guards.Num):
                assert lit.value == threshold(a, sigs, counters), (text, lit.value)
        idx = len(compiled)
        compiled.append(c)
        texts.append(text)
        for v in boundary_vectors(t, base_vector(rnd), sigs, counters):
            if _in_type(v, sigs, counters):
                rows.append((idx, v))
    lib = native_library(gen_dir, abs32, [c.cxx for c in compiled])
    got_native = native_eval(lib, rows)
    checked = 0
    for (idx, v), nat in zip(rows, got_native):
        want = oracle(batch[idx][0], v, sigs, counters)
        py = guards.evaluate(compiled[idx].tree, python_values(v, counters))
        assert py == want, f"Python evaluator: {texts[idx]!r} on {v} gave {py}, want {want}"
        assert nat == want, f"native C++ ({compiled[idx].cxx}): {texts[idx]!r} on {v} gave {nat}, want {want}"
        checked += 1
    return checked


def _lowered_atoms(node):
    if isinstance(node, guards.Not):
        yield from _lowered_atoms(node.arg)
    elif isinstance(node, guards.BoolOp):
        for a in node.args:
            yield from _lowered_atoms(a)
    else:
        yield node


rnd_vector = st.tuples(*[st.integers(-40000, 40000) for _ in SLOTS])


# No shrinking: each shrink step is a compile, and the failure message
# already names the guard, its C++ and the input.
@pytest.mark.slow
@settings(max_examples=6, deadline=None, phases=[Phase.explicit, Phase.reuse, Phase.generate],
          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow, HealthCheck.data_too_large])
@given(batch=st.lists(st.tuples(tree(signals_for(["c0", "c1", "c2"])), rnd_vector), min_size=40, max_size=40))
def test_every_guard_shape_agrees_natively_and_in_python_at_its_boundaries(generated, batch):
    checked = run_batch(generated, batch)
    # every guard was checked at least on its base vector and its boundaries
    assert checked >= len(batch)


# Fixed cases the issue names: each fails under one mutation of guards.py.
FIXED = [
    (("lit", "theta_G", False, "<", "-30", True), (0,) * len(SLOTS)),        # -30 > theta_G
    (("lit", "theta_G", False, "<", "-30.126", False), (0,) * len(SLOTS)),   # rounds to -3013, truncates to -3012
    (("lit", "t_state", False, ">", "0.2506", False), (0,) * len(SLOTS)),    # 250.6 ms: 251, not 250
    (("lit", "c0", True, ">=", "3.6", True), (0,) * len(SLOTS)),             # 3.6 <= abs(rolls): 4
    (("lit", "theta_G", False, ">", "k_lean", True), (0,) * len(SLOTS)),     # tunable on the left
]


def test_named_shapes_at_their_boundaries(generated):
    checked = run_batch(generated, FIXED)
    # base + at/below/above each threshold (both signs under abs): nothing skipped
    assert checked == 4 + 4 + 4 + 7 + 4
