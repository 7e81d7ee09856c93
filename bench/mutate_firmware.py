"""Mutation score of the firmware core's safety, PID and homing code.

    python bench/mutate_firmware.py [--only w2r_pid.cpp,...] [--survivors FILE] [--rerun FILE]

No maintained C++ mutation tool installs from the registries here, so this
is a small one of our own. Each mutant changes one token of one line of
firmware/lib/w2r_core/src/{w2r_safety.h,w2r_safety.cpp,w2r_pid.h,w2r_pid.cpp,
w2r_homing.h}: a relational operator one step (< <=, > >=, == !=), an
arithmetic one (+ -, * /, += -=, ++ --), && ||, a `!` dropped, an integer
literal plus one, true false. Comments, strings and preprocessor lines
are left alone. The mutant is compiled natively with the suite's flags
(g++ -std=c++11 -Wall -Wextra -Werror -O0 with ASan and UBSan; a mutant that does not compile is
"incompetent", not killed) into the firmware test programs that include the
file (firmware/test/test_*.cpp, as tests/test_firmware_core.py builds them;
the unchanged sources are compiled once), which then run: a non-zero exit,
a crash or a time-out kills it. Prints killed / survived per file and each
survivor (file:line, the line before and after).

A survivor whose object code is byte-identical to the original's is
equivalent by construction, and is counted apart, not as a survivor: every
source that is or includes the mutated file is compiled with optimisation
by each compiler of EQUIV_COMPILERS found here (the host's g++ -O2, and the
board's avr-g++ -Os for the ATmega4809's core, 16-bit int), and each object
compared with the unmutated one's. Only a survivor is checked (a mutant the
tests kill stays killed, whatever its code), and a mutant is equivalent only
if every compiler gives the same bytes for every such source: a difference
anywhere (even one the tests could not see) keeps it a survivor, to be
killed or argued.

Two more machine checks, each enough on its own, for a survivor whose
objects differ: clang 19's optimised LLVM IR (names, comments and metadata
dropped) identical to the original's for every such source, for the host
and for avrxmega3, at -O2 or at -O3 (instcombine makes `v < lo ? lo : v`
and `v <= lo ? lo : v` the same llvm.smax); and, for a mutant inside a pure
helper (a function at namespace scope of scalar arguments), a z3 proof
(bench/ir_smt.py) that the helper's mutant returns the original's value
for every argument on which the original is defined, on both targets; for
one inside a loop-free method, the same proof over every state of the
object and of what its arguments point to (every byte left as the
original leaves it)
(`apt-get install clang-19`, `pip install -e .[bench]` for z3; without them
these checks prove nothing and the object-code check stands alone). The
provers check themselves on a clamp before each run. --rerun FILE runs only
the mutants a previous --survivors FILE lists (matched by line text), for
iterations; a figure for the table is a full run.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "firmware" / "lib" / "w2r_core" / "src"
GEN = ROOT / "firmware" / "src" / "generated"
TESTS = ROOT / "firmware" / "test"
FILES = ["w2r_safety.h", "w2r_safety.cpp", "w2r_pid.h", "w2r_pid.cpp", "w2r_homing.h"]
CXX = os.environ.get("CXX", "g++")
# the suite's warning flags and its sanitizer variant (an out-of-bounds write
# or signed overflow is a failure there too); -O0: the compile is most of a
# mutant's cost
FLAGS = ["-std=c++11", "-Wall", "-Wextra", "-Werror", "-O0", "-fsanitize=address,undefined",
         "-fno-sanitize-recover=all"]
TIMEOUT_S = 60
# (name, command): the optimising compiles whose objects decide equivalence.
# -O2 / -Os fold what a mutant cannot change (a bound both branches of a
# clamp give, a store the next line overwrites) and keep what it can; -w: a
# mutant's new warning is no difference in code. avrxmega3 is the
# ATmega4809's architecture (no device specs needed for a compile).
EQUIV_COMPILERS = [
    ("g++ -O2", [CXX, "-std=c++11", "-O2", "-w"]),
    ("avr-g++ -Os", ["avr-g++", "-mmcu=avrxmega3", "-std=gnu++11", "-Os", "-w"]),
]

# The second check, for a survivor whose objects differ: clang's optimised
# LLVM IR, which canonicalises what the two back ends lay out differently
# (instcombine turns `v < lo ? lo : v` and `v <= lo ? lo : v` alike into
# llvm.smax, a clamp's equal-value branch disappears). Clang 19 (Debian
# bookworm's clang-19): clang 14 keeps such a pair as two different
# icmp/select forms. Each mutant is compiled for the host (32-bit int) and
# for avrxmega3 (16-bit int: a difference only the board's int width shows
# stays one); at -O2 and at -O3, and the IR of either level decides, each on
# its own: identical IR for every source and both targets at that level.
CLANG = os.environ.get("W2R_MUT_CLANG", "clang++-19")
AVR_INCLUDE = "/usr/lib/avr/include"   # avr-libc's <stdint.h>, <math.h> for the avr target
IR_TARGETS = [("x86_64", []), ("avr", ["--target=avr", "-mmcu=avrxmega3", "-isystem", AVR_INCLUDE])]
IR_LEVELS = ["-O2", "-O3"]

# The third, for a survivor inside a pure helper of the file (a function at
# namespace scope of scalar arguments: clamp32, cap_for, clamp16, native):
# the helper alone, original and mutant, behind an extern "C" wrapper, each
# compiled by clang at -O2 for both targets, and bench/ir_smt.py proves with
# z3 that over every argument value the mutant returns what the original
# does wherever the original is defined (or finds the arguments where they
# differ, or declines: a call out of the helper, a loop). z3-solver is the
# bench extra's.
_SCALAR = r"(?:u?int(?:8|16|32|64)_t|int|unsigned|bool|float|double)"
_HELPER = re.compile(r"^(?:inline |static |__attribute__\(\([^)]*\)\) )*(%s) (\w+)\(([^)]*)\)\s*\{" % _SCALAR)

# (pattern, replacement): one token each; the lookarounds keep << >> -> ++ etc. whole
SWAPS = [
    (r"(?<![<>=!])<(?![<=])", "<="), (r"<=", "<"), (r"(?<![<>=\-])>(?![>=])", ">="), (r">=", ">"),
    (r"==", "!="), (r"!=", "=="), (r"&&", "||"), (r"\|\|", "&&"),
    (r"(?<![+])\+(?![+=])", "-"), (r"(?<![-])-(?![-=>])", "+"), (r"\+=", "-="), (r"-=", "+="),
    (r"\+\+", "--"), (r"--", "++"), (r"(?<![/*])\*(?![=/])", "/"), (r"(?<![/*])/(?![=/*])", "*"),
    (r"!(?!=)", ""), (r"\btrue\b", "false"), (r"\bfalse\b", "true"),
]
INT = re.compile(r"(?<![\w.])([0-9]+)(?![\w.])")


def code_spans(line: str):
    """(start, end) of the parts of a line that are code (not a // comment or a string)."""
    if line.lstrip().startswith("#"):
        return []
    spans, i, start, n = [], 0, 0, len(line)
    while i < n:
        if line.startswith("//", i):
            break
        if line[i] in "\"'":
            spans.append((start, i))
            q = line[i]
            i += 1
            while i < n and line[i] != q:
                i += 2 if line[i] == "\\" else 1
            start = i + 1
        i += 1
    spans.append((start, min(i, n)))
    return [(a, b) for a, b in spans if b > a]


def mutants(text: str):
    """(line number, new line text, old line text) for every mutant of a file."""
    in_block = False
    for no, line in enumerate(text.split("\n"), 1):
        if in_block:
            if "*/" in line:
                in_block = False
            continue
        if line.lstrip().startswith("/*"):
            in_block = "*/" not in line
            continue
        if "static_assert" in line:
            continue   # a compile-time check: its mutants only fail to compile
        for a, b in code_spans(line):
            seg = line[a:b]
            seen = set()
            for pat, rep in SWAPS:
                for m in re.finditer(pat, seg):
                    new = line[:a + m.start()] + rep + line[a + m.end():]
                    if new not in seen:
                        seen.add(new)
                        yield no, new, line
            for m in INT.finditer(seg):
                new = line[:a + m.start()] + str(int(m.group(1)) + 1) + line[a + m.end():]
                yield no, new, line


def _includes(path: Path, dirs, seen=None) -> set:
    seen = set() if seen is None else seen
    for inc in re.findall(r'^#include "([^"]+)"', path.read_text(), re.M):
        for d in dirs:
            p = d / inc
            if p.is_file() and p not in seen:
                seen.add(p)
                _includes(p, dirs, seen)
    return seen


def run(compile_cmd, cwd, timeout=300):
    return subprocess.run(compile_cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def optimised_objects(src: Path, dirs, out_dir: Path) -> dict:
    """{compiler name: object bytes} of src as each compiler of
    EQUIV_COMPILERS found here builds it (None where it does not compile).
    The object names src's path (its FILE symbol): compare only builds of
    the same path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    got = {}
    for name, cmd in EQUIV_COMPILERS:
        if shutil.which(cmd[0]) is None:
            continue
        obj = out_dir / f"{src.name}.{name.split()[0]}.o"
        r = run([*cmd, *[f"-I{d}" for d in dirs], "-c", str(src), "-o", str(obj)], out_dir)
        got[name] = obj.read_bytes() if r.returncode == 0 else None
    return got


# what names a thing, not what it computes: the module's and file's name,
# comments, metadata (debug, TBAA, loop hints) and the references to it
_IR_DROP = re.compile(r"^(;|source_filename|!|target )")
_IR_MD = re.compile(r",? *![\w.]+ !\d+|, *!\d+")


def normalised_ir(text: str) -> str:
    """LLVM IR text without its names of files, comments and metadata."""
    keep = [_IR_MD.sub("", line).rstrip() for line in text.split("\n") if not _IR_DROP.match(line)]
    return "\n".join(line for line in keep if line)


def clang_ir(src: Path, dirs, out_dir: Path) -> dict:
    """{(level, target): normalised IR} of src as clang (CLANG) optimises it,
    {} where clang is not installed, None for a build that fails."""
    if shutil.which(CLANG) is None:
        return {}
    out_dir.mkdir(parents=True, exist_ok=True)
    got = {}
    for level in IR_LEVELS:
        for target, flags in IR_TARGETS:
            out = out_dir / f"{src.name}.{target}{level}.ll"
            r = run([CLANG, *flags, "-std=c++11", level, "-w", "-S", "-emit-llvm", *[f"-I{d}" for d in dirs],
                     "-c", str(src), "-o", str(out)], out_dir)
            got[(level, target)] = normalised_ir(out.read_text()) if r.returncode == 0 else None
    return got


def same_ir(base: dict, mutant: dict) -> list:
    """The optimisation levels at which every (source, target) IR of the
    mutant equals the original's ([] when none, or clang is missing). A
    pair the original does not build is left out (a test program's fake
    board for the avr target: its 1 << 20-byte buffer is no 16-bit-int
    array); score_file names them and requires every core source."""
    levels = []
    for level in IR_LEVELS:
        pairs = [(base[u][k], mutant[u].get(k)) for u in base for k in base[u]
                 if k[0] == level and base[u][k] is not None]
        if pairs and all(a is not None and a == b for a, b in pairs):
            levels.append(level)
    return levels


def helper_at(text: str, no: int):
    """(name, return type, [(type, name)], first line, last line) of the
    pure helper whose body holds line `no` (1-based), or None."""
    lines = text.split("\n")
    for i, line in enumerate(lines):
        m = _HELPER.match(line)
        if not m:
            continue
        params = [p.strip() for p in m.group(3).split(",") if p.strip()]
        typed = [re.fullmatch(r"(?:const )?(%s) (\w+)" % _SCALAR, p) for p in params]
        if not all(typed):
            continue
        end = i
        if line.count("{") != line.count("}"):
            end = next((j for j in range(i + 1, len(lines)) if lines[j] == "}"), None)
            if end is None:
                continue
        if i + 1 <= no <= end + 1:
            return m.group(2), m.group(1), [t.groups() for t in typed], i + 1, end + 1
    return None


def helper_unit(text: str, helper) -> str:
    """The file up to the end of `helper`, its open blocks closed, and an
    extern "C" w2r_probe calling it (the namespaces' names qualify it)."""
    name, ret, params, _, last = helper
    head = "\n".join(text.split("\n")[:last])
    stack = []
    for m in re.finditer(r"namespace(?:\s+(\w+))?\s*\{|\{|\}", re.sub(r"//[^\n]*", "", head)):
        if m.group(0) == "}":
            stack.pop()
        else:
            stack.append(m.group(1) if m.group(0).startswith("namespace") else None)
    qual = "::".join(n for n in stack if n)
    args = ", ".join(f"{t} {n}" for t, n in params)
    call = ", ".join(n for _, n in params)
    return (f"{head}\n" + "}\n" * len(stack)
            + f'extern "C" {ret} w2r_probe({args}) {{ return {qual + "::" if qual else ""}{name}({call}); }}\n')


def _probe_ir(src: Path, flags, dirs, link, out_dir: Path, keep=None):
    """clang -O2's IR of a probe unit, or None if it does not build. A call
    out of it into another source (round_to_i32 in w2r_estimator.cpp) is
    inlined: those sources' IR linked in (llvm-link), everything but
    w2r_probe internalised and optimised again (opt -O2), so the proof sees
    the called code, not an unknown function."""
    ll = src.with_suffix(".ll")
    # -ffp-contract=off: no llvm.fmuladd, which may or may not round twice
    cmd = [CLANG, *flags, "-std=c++11", "-O2", "-ffp-contract=off", "-w", "-emit-llvm", *[f"-I{d}" for d in dirs]]
    if run([*cmd, "-S", str(src), "-o", str(ll)], out_dir).returncode != 0:
        return None
    text = ll.read_text()
    if keep is None:
        keep = "w2r_probe"
    elif callable(keep):
        keep = keep(text)
        if keep is None:
            return None
    if not link or not re.search(r"call [^\n]*@(?!llvm\.)", text):
        return text
    suffix = CLANG[len("clang++"):]   # "-19": the same LLVM's llvm-link and opt
    bcs = [src.with_suffix(".bc")]
    if run([*cmd, "-c", str(src), "-o", str(bcs[0])], out_dir).returncode != 0:
        return None
    for other in link:
        bc = out_dir / f"{other.name}.{src.stem}.bc"
        if run([*cmd, "-c", str(other), "-o", str(bc)], out_dir).returncode == 0:
            bcs.append(bc)
    linked = out_dir / f"{src.stem}.linked.bc"
    if run([f"llvm-link{suffix}", *map(str, bcs), "-o", str(linked)], out_dir).returncode != 0:
        return None
    r = run([f"opt{suffix}", f"--internalize-public-api-list={keep}", "--passes=internalize,default<O2>",
             str(linked), "-S", "-o", str(ll)], out_dir)
    return ll.read_text() if r.returncode == 0 else None


_METHOD = re.compile(r"^(?:[\w:<>]+[ *&]+)+(\w+)::(\w+)\(")


def method_at(text: str, no: int):
    """(class, method) of the out-of-line method (no constructor) whose body
    holds line `no`, or None."""
    lines = text.split("\n")
    for i, line in enumerate(lines):
        m = _METHOD.match(line)
        if not m or m.group(1) == m.group(2):
            continue
        end = next((j for j in range(i + 1, len(lines)) if lines[j] == "}"), None)
        if end is not None and i + 1 <= no <= end + 1:
            return m.group(1), m.group(2)
    return None


def prove_method(original: str, mutated: str, no: int, name: str, dirs, out_dir: Path, link=()):
    """("proven" | "differs" | "declined", detail) for a mutant inside a
    method: bench/ir_smt.py on the method alone (the file's other functions
    and those it calls from `link` inlined), with the object and each
    argument it points to as memory of any contents: for every such state
    and argument on which the original is defined, the mutant leaves every
    byte of them as the original does (and returns the same). Then the
    mutant, which changes only this method, behaves as the original in any
    sequence of calls."""
    import ir_smt
    where = method_at(original, no)
    if where is None or method_at(mutated, no) != where:
        return "declined", "not inside a method"
    cls, meth = where
    pattern = re.compile(r"@(_ZN\w*?%d%s%d%sE\w*)\(" % (len(cls), cls, len(meth), meth))

    def mangled(text):
        m = pattern.search(text)
        return m.group(1) if m else None
    out_dir.mkdir(parents=True, exist_ok=True)
    for target, flags in IR_TARGETS:
        irs = []
        for tag, text in (("a", original), ("b", mutated)):
            src = out_dir / f"unit_{tag}_{target}_{name}"
            src.write_text(text)
            ir = _probe_ir(src, flags, dirs, link, out_dir, keep=mangled)
            if ir is None:
                return "declined", f"{cls}::{meth} does not build for {target}"
            irs.append(ir)
        fn = mangled(irs[0])
        verdict, detail = ir_smt.prove(irs[0], irs[1], fn, timeout_ms=120000)
        if verdict != "proven":
            return verdict, f"{target}: {detail}"
    return "proven", f"{cls}::{meth}(), z3 over every state and argument, {' and '.join(t for t, _ in IR_TARGETS)}"


def prove_helper(original: str, mutated: str, no: int, dirs, out_dir: Path, link=()):
    """("proven" | "differs" | "declined", detail) for a mutant of line `no`
    by bench/ir_smt.py on its helper, on every target of IR_TARGETS; `link`:
    the other sources whose functions the helper may call."""
    import ir_smt
    helper = helper_at(original, no)
    if helper is None or helper_at(mutated, no) is None:
        return "declined", "not inside a pure helper"
    if shutil.which(CLANG) is None:
        return "declined", f"{CLANG} not found"
    out_dir.mkdir(parents=True, exist_ok=True)
    for target, flags in IR_TARGETS:
        irs = []
        for tag, text in (("a", original), ("b", mutated)):
            src = out_dir / f"probe_{tag}_{target}.cpp"
            src.write_text(helper_unit(text, helper_at(text, no)))
            ir = _probe_ir(src, flags, dirs, link, out_dir)
            if ir is None:
                return "declined", f"the probe does not build for {target}"
            irs.append(ir)
        verdict, detail = ir_smt.prove(irs[0], irs[1], "w2r_probe")
        if verdict != "proven":
            return verdict, f"{target}: {detail}"
    return "proven", f"{helper[0]}(), z3 over every argument, {' and '.join(t for t, _ in IR_TARGETS)}"


class Builder:
    """Objects of the unchanged sources, compiled once; a mutant recompiles
    the sources that include the mutated file and links each test program."""

    def __init__(self, work: Path, programs):
        self.work = work
        self.src = work / "src"
        shutil.copytree(CORE, self.src)
        self.dirs = [self.src, GEN, TESTS]
        self.cpp = sorted(self.src.glob("*.cpp")) + [GEN / "w2r_tables.cpp"]
        self.programs = programs
        self.objs = {}
        for s in self.cpp + [TESTS / f"test_{p}.cpp" for p in programs]:
            self.objs[s] = self.compile(s, work / "base")
            assert self.objs[s], f"the unmutated {s.name} does not compile"

    def compile(self, src: Path, out_dir: Path):
        out_dir.mkdir(parents=True, exist_ok=True)
        obj = out_dir / (src.name + ".o")
        r = run([CXX, *FLAGS, *[f"-I{d}" for d in self.dirs], "-c", str(src), "-o", str(obj)], self.work)
        return obj if r.returncode == 0 else None

    def users(self, name: str):
        """Sources (core, tables, tests) that are or include `name`."""
        return [s for s in self.objs if s.name == name or any(p.name == name for p in _includes(s, self.dirs))]

    def optimised(self, src: Path, out_dir: Path) -> dict:
        return optimised_objects(src, self.dirs, out_dir)

    def ir(self, src: Path, out_dir: Path) -> dict:
        return clang_ir(src, self.dirs, out_dir)

    def link(self, program: str, objs: dict, out: Path):
        test = TESTS / f"test_{program}.cpp"
        srcs = [test] + self.cpp
        r = run([CXX, *FLAGS, *[str(objs.get(s, self.objs[s])) for s in srcs], "-o", str(out)], self.work)
        return r.returncode == 0


def covering_programs(name: str):
    """The firmware test programs that include `name` (its .h for a .cpp),
    the controller's (the slowest to build and run) last."""
    header = name.replace(".cpp", ".h")
    out = []
    for t in sorted(TESTS.glob("test_*.cpp")):
        if any(p.name == header for p in _includes(t, [CORE, GEN, TESTS])):
            out.append(t.stem[len("test_"):])
    return sorted(out, key=lambda p: p == "controller")


def previous_survivors(path: str, name: str) -> set:
    """{(line before, line after), stripped} of the SURVIVED / EQUIVALENT
    entries for `name` in a survivors file this tool wrote (--rerun): by
    text, not line number, so an edit elsewhere in the file keeps them."""
    got, lines = set(), Path(path).read_text().split("\n")
    for i, line in enumerate(lines):
        m = re.match(r"(SURVIVED|EQUIVALENT) (\S+):(\d+)", line)
        if (m and m.group(2) == name and i + 2 < len(lines) and lines[i + 1].startswith("    - ")
                and lines[i + 2].startswith("    + ")):
            got.add((lines[i + 1][len("    - "):].strip(), lines[i + 2][len("    + "):].strip()))
    return got


def score_file(name: str, survivors_out, only=None) -> tuple:
    programs = covering_programs(name)
    assert programs, f"no firmware test includes {name}"
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="w2r-fwmut-") as tmp:
        work = Path(tmp)
        b = Builder(work, programs)
        for p in programs:      # the unmutated programs pass: else every mutant would be "killed"
            exe = work / f"base-{p}"
            assert b.link(p, {}, exe) and subprocess.run([str(exe)], capture_output=True).returncode == 0, p
        target = b.src / name
        original = target.read_text()
        killed = survived = incompetent = equivalent = 0
        lines = original.split("\n")
        users = b.users(name)
        # the unmutated file's optimised objects, for the survivors' comparison
        base_code = {u: b.optimised(u, work / "opt-base") for u in users}
        # the core's sources must build with every compiler; a test program
        # may not (test_controller.cpp's fake board is too big for the AVR):
        # that build is left out of the comparison (None on both sides), named
        assert base_code and all(None not in base_code[u].values() for u in users if u in b.cpp), name
        no_obj = sorted({f"{u.name} for {c}" for u in users for c, v in base_code[u].items() if v is None})
        if no_obj:
            print(f"mutate_firmware: no object of {', '.join(no_obj)}: left out of the object-code check",
                  file=sys.stderr, flush=True)
        compilers = sorted({c for code in base_code.values() for c in code})
        base_ir = {u: b.ir(u, work / "ir-base") for u in users}
        assert all(None not in base_ir[u].values() for u in users if u in b.cpp), f"{CLANG} does not build {name}"
        left_out = sorted({f"{u.name} for {k[1]}" for u in users for k, v in base_ir[u].items() if v is None})
        if left_out:
            print(f"mutate_firmware: {CLANG} does not build {', '.join(left_out)}: left out of the IR check",
                  file=sys.stderr, flush=True)
        if any(base_ir.values()):
            compilers.append(f"or {CLANG} IR, or z3")
        for i, (no, new, old) in enumerate(mutants(original)):
            if only is not None and (old.strip(), new.strip()) not in only:
                continue
            mutated = "\n".join(lines[:no - 1] + [new] + lines[no:])
            target.write_text(mutated)
            mdir = work / f"m{i}"
            objs, ok, dead = {}, True, False
            for p in programs:
                # a unit test first (cheap, and it kills most), then the
                # controller's; each with every source it links that is or
                # includes the file (for a header: an inline function the
                # test itself does not call, such as Pid::Gain::set, is
                # only in the core sources' objects)
                linked = set(b.cpp) | {TESTS / f"test_{p}.cpp"}
                need = [u for u in users if u in linked]
                for u in need:
                    if u not in objs:
                        objs[u] = b.compile(u, mdir)
                        if objs[u] is None:
                            ok = False
                            break
                if not ok:
                    break
                exe = mdir / f"test_{p}"
                if not b.link(p, objs, exe):
                    ok = False
                    break
                try:
                    r = subprocess.run([str(exe)], capture_output=True, timeout=TIMEOUT_S,
                                       env=dict(os.environ, ASAN_OPTIONS="detect_leaks=1"))
                    dead = r.returncode != 0
                except subprocess.TimeoutExpired:
                    dead = True
                if dead:
                    break
            same = ok and not dead and all(b.optimised(u, mdir / "opt") == base_code[u] for u in users)
            ir_levels = [] if same or not ok or dead else same_ir(base_ir, {u: b.ir(u, mdir / "ir") for u in users})
            others = [c for c in b.cpp if c.name != name]
            smt = ("declined", "") if same or ir_levels or not ok or dead else \
                prove_helper(original, mutated, no, b.dirs, mdir / "smt", others)
            if smt[0] == "declined" and method_at(original, no) and not (same or ir_levels or not ok or dead):
                smt = prove_method(original, mutated, no, name, b.dirs, mdir / "smt", others)
            target.write_text(original)
            shutil.rmtree(mdir, ignore_errors=True)
            if not ok:
                incompetent += 1
            elif dead:
                killed += 1
            elif same:
                equivalent += 1
                objs = ", ".join(c for c in compilers if "IR" not in c)
                print(f"EQUIVALENT {name}:{no} (object code identical: {objs})\n"
                      f"    - {old.strip()}\n    + {new.strip()}", file=survivors_out, flush=True)
            elif ir_levels:
                equivalent += 1
                print(f"EQUIVALENT {name}:{no} ({CLANG} IR identical at {' and '.join(ir_levels)}, "
                      f"{' and '.join(t for t, _ in IR_TARGETS)})\n"
                      f"    - {old.strip()}\n    + {new.strip()}", file=survivors_out, flush=True)
            elif smt[0] == "proven":
                equivalent += 1
                print(f"EQUIVALENT {name}:{no} (proven: {smt[1]})\n"
                      f"    - {old.strip()}\n    + {new.strip()}", file=survivors_out, flush=True)
            else:
                survived += 1
                why = f" (z3: differs at {smt[1]})" if smt[0] == "differs" else ""
                print(f"SURVIVED {name}:{no}{why}\n    - {old.strip()}\n    + {new.strip()}", file=survivors_out,
                      flush=True)
    return killed, survived, equivalent, incompetent, time.monotonic() - t0, programs, compilers


def self_check(work: Path):
    """The provers on a known pair before a run: clamp32's `v >= hi` (at
    v == hi both give hi) is equivalent by clang's IR and by z3, `hi + 1`
    by neither. Raises if either check says otherwise (then no figure of
    this run would mean anything)."""
    src = ("#include <stdint.h>\nnamespace w2r {\nnamespace {\n"
           "int32_t clamp32(int32_t v, int32_t lo, int32_t hi) { return v < lo ? lo : v > hi ? hi : v; }\n"
           "}\nint32_t use(int32_t v, int32_t c) { return clamp32(v, -c, c); }\n}\n")
    variants = {"same": src.replace("v > hi ? hi", "v >= hi ? hi"), "real": src.replace("? hi :", "? hi + 1 :")}
    got = {}
    for tag, text in [("base", src), *variants.items()]:
        (work / tag).mkdir(parents=True, exist_ok=True)
        (work / tag / "clamp.cpp").write_text(text)
        got[tag] = {"u": clang_ir(work / tag / "clamp.cpp", [], work / tag)}
    for tag, want in (("same", True), ("real", False)):
        ir_ok = bool(same_ir(got["base"], got[tag]))
        smt = prove_helper(src, variants[tag], 4, [], work / tag / "smt")[0] == "proven"
        if got["base"]["u"] and (ir_ok, smt) != (want, want):
            raise SystemExit(f"mutate_firmware: the equivalence checks fail their self-check on clamp32 "
                             f"({tag}: IR {ir_ok}, z3 {smt}); nothing run")


def main(argv=None, survivors_out=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default=",".join(FILES))
    ap.add_argument("--survivors")
    ap.add_argument("--rerun", metavar="FILE",
                    help="only the mutants a previous run's --survivors FILE lists (survived or equivalent)")
    ap.add_argument("--table-rows", action="store_true", help="rows only (bench_mutation.py prints the header)")
    args = ap.parse_args(argv)
    if shutil.which(CXX) is None:
        print(f"mutate_firmware: {CXX} not found", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="w2r-fwmut-check-") as tmp:
        self_check(Path(tmp))
    # read before --survivors (it may name the same file) is opened for writing
    rerun = {name: previous_survivors(args.rerun, name) for name in args.only.split(",")} if args.rerun else {}
    out = open(args.survivors, "w") if args.survivors else (survivors_out or sys.stderr)
    if not args.table_rows:
        print("| file | mutants | killed | survived | equivalent | incompetent | score | wall s |")
        print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for name in args.only.split(","):
        k, s, e, o, wall, programs, compilers = score_file(name, out, rerun.get(name))
        # equivalent mutants are no test's to kill: out of the score, shown apart
        score = 100.0 * k / (k + s) if k + s else 0.0
        what = ", ".join("test_" + p for p in programs) + (f"; only {args.rerun}'s survivors" if args.rerun else "")
        print(f"| firmware/.../{name} ({what}) | {k + s + e + o} | {k} | {s} | "
              f"{e} ({', '.join(compilers)}) | {o} | {score:.1f} % | {wall:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
