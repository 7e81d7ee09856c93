"""The generator's contract over a generated corpus of mistaken and hostile
specs (issue 13): every mutation of the default spec either fails with exit
code 2, every error a `file:line:col:` sentence, and nothing written; or it
passes and its firmware compiles with -Werror in both builds (the HIL's
native g++ flags and the AVR proxy's avr-g++ flags).

The mutations are derived, not listed: every field of the schema at and past
each of its bounds and with values of the wrong type, every section and key
removed, misspelt and doubled, the free-form geometry's numbers, state and counter names that collide with each
other, with signals or with generated identifiers, guards at the limits of
the guard language and of the firmware's integer types, and YAML nesting and
aliases at and past the loader's bounds.

Compiling a few hundred firmwares would take minutes, so accepted variants
are grouped by their generated C++ (spec hash masked: it is a u32 constant
either way) and each distinct output is compiled once per toolchain, as one
translation unit holding main.cpp, the core library, the tables and a probe
that touches every generated symbol, with -fsyntax-only; an output whose
every input (compiler, flags, included files) is unchanged since it last
compiled clean is found in the shared build cache instead.
"""
from __future__ import annotations

import collections
import contextlib
import io
import json
import multiprocessing
import os
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor

import yaml

import pytest

from test_codegen_compile import PROBE
from toolchains import have_tool, require_tool
from w2r.codegen import cli, yamlsrc
from w2r.codegen.schema import F
from w2r.codegen.validate import MAX_STATES, MAX_TRANSITIONS, SCHEMA
from w2r.hil import build as hil_build

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CORE = os.path.join(ROOT, "firmware", "lib", "w2r_core", "src")
MAIN = os.path.join(ROOT, "firmware", "src", "main.cpp")
CXX_FILES = ("w2r_config.h", "w2r_gait.h", "w2r_tables.cpp", "w2r_protocol.h")
ERROR_LINE = re.compile(r"^(?P<path>.+?):(?P<line>\d+):(?P<col>\d+): (?P<msg>\S.*)$")


# --- locating values in the default spec --------------------------------------
def _entries(node, path=()):
    """(path, key node, value node) of every mapping entry and list item."""
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            yield path + (k.value,), k, v
            yield from _entries(v, path + (k.value,))
    elif isinstance(node, yaml.SequenceNode):
        for i, v in enumerate(node.value):
            yield path + (i,), None, v
            yield from _entries(v, path + (i,))


class Spec:
    def __init__(self, text: str):
        self.text = text
        self.entries = {p: (k, v) for p, k, v in _entries(yaml.compose(text))}

    def replace_value(self, path, new: str) -> str:
        _, v = self.entries[path]
        return self.text[:v.start_mark.index] + new + self.text[v.end_mark.index:]

    def _flow(self, path) -> bool:
        parent = self.entries.get(path[:-1])
        return parent is not None and parent[1].flow_style

    def delete_key(self, path) -> str:
        k, v = self.entries[path]
        if self._flow(path):
            end = v.end_mark.index
            rest = self.text[end:]
            m = re.match(r"\s*,\s*", rest)
            if m:
                return self.text[:k.start_mark.index] + rest[m.end():]
            start = self.text.rfind(",", 0, k.start_mark.index)
            return self.text[:start] + rest
        start = self.text.rfind("\n", 0, k.start_mark.index) + 1
        end = self.text.find("\n", v.end_mark.index - 1)
        return self.text[:start] + self.text[end + 1:]

    def rename_key(self, path, new: str) -> str:
        k, _ = self.entries[path]
        return self.text[:k.start_mark.index] + new + self.text[k.end_mark.index:]

    def duplicate_key(self, path) -> str:
        k, v = self.entries[path]
        entry = self.text[k.start_mark.index:v.end_mark.index]
        if self._flow(path):
            return self.text[:v.end_mark.index] + ", " + entry + self.text[v.end_mark.index:]
        indent = " " * k.start_mark.column
        end = self.text.find("\n", v.end_mark.index - 1)
        return self.text[:end + 1] + indent + entry + "\n" + self.text[end + 1:]


# --- the corpus ---------------------------------------------------------------
JUNK = ["abc", "[1, 2]", "{a: 1}", "~", "true", ".nan", ".inf", "-.inf", "1" + "0" * 400, "1" + "0" * 5000,
        "0x7fffffffffffffffff", "1e400", "2001-12-14", '"12"', "!!binary aGk=", "[[[[[[]]]]]]"]


def _fmt(v):
    if isinstance(v, float):
        return repr(v) if ("e" in repr(v) or "." in repr(v)) else repr(v) + ".0"
    return str(v)


def _bound_values(f: F):
    """Values at and just past each bound of a numeric field."""
    out = []
    step = 1 if f.kind == "int" else None
    for b, sign in ((f.lo, -1), (f.hi, +1)):
        if b is None:
            continue
        eps = step or max(abs(b) * 1e-6, 1e-9)
        out += [b, b + sign * eps]
        if f.kind == "float" and b == int(b):
            out.append(int(b))   # an integer where a float is expected
    if f.lo is None:
        out.append(-1)
    if f.hi is None:
        out += [10 ** 6, 10 ** 15]
    return out


def _schema_leaves(fields: dict, path=()):
    for name, f in fields.items():
        p = path + (name,)
        if f.kind == "map" and f.fields:
            yield from _schema_leaves(f.fields, p)
        else:
            yield p, f


def field_variants(spec: Spec):
    n = 0
    for path, f in _schema_leaves(SCHEMA):
        if path not in spec.entries:
            continue
        key = ".".join(path)
        vals = []
        if f.choices is not None:
            vals += list(f.choices)
            vals += [max(c for c in f.choices) + 1] if all(isinstance(c, (int, float)) for c in f.choices) else ["nope"]
        if f.kind in ("int", "float") and f.choices is None:
            vals += _bound_values(f)
        for v in dict.fromkeys(_fmt(v) for v in vals):
            yield f"value:{key}={v[:24]}", spec.replace_value(path, v)
        # one junk value per field, rotating through the list
        yield f"junk:{key}={JUNK[n % len(JUNK)][:16]}", spec.replace_value(path, JUNK[n % len(JUNK)])
        n += 1


def geometry_variants(spec: Spec):
    """The free-form geometry section (w2r.codegen.geometry): one hostile value per number."""
    values = ["0", "-1e9", ".nan", "x", "1" + "0" * 30, "[1]"]
    leaves = [p for p, (_, v) in spec.entries.items() if p[0] == "geometry" and isinstance(v, yaml.ScalarNode)
              and re.fullmatch(r"-?[0-9.]+", v.value)]
    for n, path in enumerate(leaves):
        v = values[n % len(values)]
        yield f"geometry:{'.'.join(map(str, path))}={v[:8]}", spec.replace_value(path, v)


def key_variants(spec: Spec):
    for path in [p for p in spec.entries if all(isinstance(x, str) for x in p) and len(p) <= 3
                 and p[0] not in ("gaits", "geometry") and not (len(p) == 3 and p[1] == "rear")]:
        key = ".".join(path)
        yield f"delete:{key}", spec.delete_key(path)
        if len(path) <= 2:
            yield f"misspell:{key}", spec.rename_key(path, path[-1][:-1] + path[-1][-1].upper() + "x")
            yield f"duplicate:{key}", spec.duplicate_key(path)


def _gaits_sub(text: str, pattern: str, new: str) -> str:
    head, sep, tail = text.partition("\ngaits:\n")
    body, gsep, rest = tail.partition("\ngeometry:\n")
    return head + sep + re.sub(pattern, new, body) + gsep + rest


STATE_NAMES = ["COUNT", "NAMES", "count", "s1", "b", "Bä", "Ω", "1B", "B-2", "_", "__x", "x" * 32, "x" * 33,
               "int", "class", "end", "STATE", "A", "S1", "MODE_WALK", "names", "D"]
COUNTER_NAMES = ["theta_G", "omega_G", "t_state", "front_deg", "rear_reached", "rolling_back", "mode",
                 "ROLLS", "Rolls", "COUNT", "count", "and", "not", "true", "abs", "walk", "stop", "int", "class",
                 "x" * 32, "x" * 33, "zähler", "9a", "t_ms", "seq", "state", "fault", "ctr_rolls", "new_count"]
GUARDS = [
    "true", "false", "not true", "true or false", "t_state > 0.5 and true", "(true)",
    "t_state >\n 0.5", "t_state >\r 0.5", "t_state\t> 0.5", "t_state > 0.5\n", "t_state\u2028> 0.5",
    "t_state \u00a0> 0.5", "t_state > \u0665", "t_state > 0.5 # comment", "t_state > 0.5;", "t_state > 0.5 \\",
    "*/ t_state > 0.5", "t_state > 0x10", "t_state > 1e3", "t_state > 5.", "t_state > .5",
    "(" * 16 + "t_state > 0.5" + ")" * 16, "(" * 17 + "t_state > 0.5" + ")" * 17,
    "(" * 250 + "t_state > 0.5" + ")" * 250,
    "not " * 16 + "t_state > 0.5", "not " * 17 + "t_state > 0.5", "not " * 10000 + "t_state > 0.5",
    " or ".join(["t_state > 0.5"] * 66), " or ".join(["t_state > 0.5"] * 67), "t_state > 0.5 and " * 20000 + "true",
    "t_state > 99999999999999999999", "t_state > 3000000", "t_state > 2147483.647", "t_state > 2147483.648",
    "t_state > -2147483.648", "t_state > " + "9" * 400, "t_state > 0.0000001",
    "theta_G < -21474836.48", "theta_G < -21474836.49", "theta_G < -180", "theta_G < -181", "theta_G == 180",
    "omega_G > 21474836.47", "omega_G > 21474836.48", "abs(omega_G) > 2000", "abs(theta_G) < 0",
    "rolls > 32767", "rolls > 32768", "rolls < -32768", "rolls < -32769", "rolls >= 2", "rolls == 1.5",
    "recoveries > steps", "rolls > t_state", "front_deg > rear_deg", "front_deg > 45.001", "front_reached",
    "mode == walk", "mode != stop", "mode == jog", "mode > walk", "walk == mode", "mode", "abs(mode) > 1",
    "abs(front_reached)", "abs(1)", "-t_state < 1", "t_state < -1", "t_state > --1", "1 < 2", "t_state",
    "", "   ", "t_state > 0.5)", "(t_state > 0.5", "t_state > 0.5 t_state", "and", "not", "abs(", "t_state >",
    "t_state => 1", "t_state = 1", "t_state > 1 && true", "t_state > 1 || true", "!true", "True", "theta_g < 0",
    "theta_G < -30 and theta_G > -120 or rolling_back and not front_reached",
]


def name_variants(text: str):
    # rename walk state C everywhere in the gaits (its key and the transitions into it)
    for n in STATE_NAMES:
        yield f"state-name:{n}", _gaits_sub(text, r"\bC\b", n)
    for n in COUNTER_NAMES:
        yield f"counter-name:{n}", text.replace("entry: [{inc: steps}]", "entry: [{inc: %s}]" % n)
        if n[0] in "RCtx":
            yield f"counter-reset:{n}", text.replace("entry: [{inc: steps}]", "entry: [{inc: steps}, {reset: %s}]" % n)
    yield "counter-not-string", text.replace("entry: [{inc: steps}]", "entry: [{inc: [steps]}]")
    yield "entry-not-list", text.replace("entry: [{inc: steps}]", "entry: {inc: steps}")
    yield "entry-two-actions", text.replace("entry: [{inc: steps}]", "entry: [{inc: steps, reset: rolls}]")
    for n in range(3, 7):   # counters widen the telemetry frame; 4 fit the 63-byte ring
        extra = ", ".join("{inc: c%d}" % i for i in range(n - 3))
        yield f"counters:{n}", text.replace("entry: [{inc: steps}]", "entry: [{inc: steps}%s]" % ("" if not extra else ", " + extra))


def guard_variants(text: str):
    old = '{to: S1, when: "t_state > 0.5"}'
    assert old in text
    for i, g in enumerate(GUARDS):
        yield f"guard:{i}:{g[:24]!r}", text.replace(old, "{to: S1, when: %s}" % json.dumps(g))
    # the same guards unquoted where YAML allows it
    for g in ("true", "t_state > 0.5 or true", "[t_state]", "{a: b}", "'t_state > 0.5'", ">- t_state > 0.5"):
        yield f"guard-raw:{g}", text.replace(old, "{to: S1, when: %s}" % g)
    block = '        transitions:\n          - {to: S1, when: "t_state > 0.5"}'
    assert block in text
    for style in (">-", ">", "|", "|-"):
        yield f"guard-block:{style}", text.replace(block, "        transitions:\n          - to: S1\n            when: %s\n"
                                                   "              t_state >\n              0.5" % style)


def _walk_chain(n_states: int, n_extra_tr: int = 0) -> str:
    """A walk gait of n states A -> W1 -> ... -> A (stop and roll unchanged)."""
    names = ["A"] + [f"W{i}" for i in range(1, n_states)]
    lines = ["  walk:", "    upright: A", "    states:"]
    for i, s in enumerate(names):
        nxt = names[(i + 1) % len(names)]
        lines += [f"      {s}:", "        targets: {front: 10, rear: 10}", "        transitions:"]
        if s == "A":
            lines.append('          - {to: S1, when: "mode == roll"}')
        lines += ['          - {to: %s, when: "t_state > 0.%d"}' % (nxt, k % 9 + 1) for k in range(1 + (n_extra_tr if i == 0 else 0))]
    return "\n".join(lines) + "\n"


def size_variants(text: str):
    head, sep, tail = text.partition("  walk:\n")
    _, gsep, rest = tail.partition("\ngeometry:\n")
    base_states = 6   # STOP, S1, S2, S3, R1, R2
    base_tr = 14      # their transitions (S1 -> A among them)
    # every state needs a way out, so 255 transitions cap a spec at 246 states here
    for n in (1, 50, MAX_TRANSITIONS - base_tr - 1, MAX_TRANSITIONS - base_tr, MAX_STATES - base_states + 1):
        yield f"states:{n + base_states}", head + _walk_chain(n) + gsep + rest
    for extra in (MAX_TRANSITIONS - base_tr - 2, MAX_TRANSITIONS - base_tr - 1):
        yield f"transitions:{base_tr + 2 + extra}", head + _walk_chain(1, extra) + gsep + rest


def nesting_variants(text: str):
    for d in (1, yamlsrc.MAX_DEPTH - 2, yamlsrc.MAX_DEPTH - 1, yamlsrc.MAX_DEPTH, 900):
        yield f"nest-flow:{d}", text.replace("  name: walk2roll-prototype", "  name: " + "[" * d + "]" * d)
        yield f"nest-block:{d}", text + "\nbogus:\n" + "".join("  " * (i + 1) + "-\n" for i in range(d))
    yield "alias-self", text + "\nbogus: &r [*r]\n"
    yield "alias-self-map", text + "\nbogus: &m {a: *m}\n"
    yield "alias-ok", text.replace("  front: {kp: 0.16", "  front: &pid {kp: 0.16").replace(
        "  rear:  {kp: 0.16, ki: 0.11, kd: 0.0055, output_limit: 0.59, integral_limit: 0.2, deadband_deg: 0}", "  rear: *pid")
    yield "alias-undefined", text.replace("  rear:  {kp: 0.16, ki: 0.11, kd: 0.0055, output_limit: 0.59, integral_limit: 0.2, deadband_deg: 0}",
                                          "  rear: *nothing")
    yield "merge-key", text.replace("  rear:  {kp: 0.16, ki: 0.11,", "  rear:  {<<: {kp: 1}, ki: 0.11,")
    for levels in (2, 4, 7):
        laughs = "bogus:\n  l0: &l0 [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
            f"  l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 10) + "]\n" for i in range(1, levels))
        yield f"laughs:10^{levels}", text + "\n" + laughs
    deep_alias = "bogus:\n  d0: &d0 " + "[" * 60 + "]" * 60 + "\n" + "".join(
        f"  d{i}: &d{i} [[*d{i - 1}]]\n" for i in range(1, 4))
    yield "alias-deepens", text + "\n" + deep_alias


def document_variants(text: str):
    yield "empty", ""
    yield "only-comment", "# nothing\n"
    yield "scalar", "42\n"
    yield "list", "- 1\n- 2\n"
    yield "two-documents", text + "\n---\nrobot: {}\n"
    yield "tab-indent", text.replace("  name: walk2roll-prototype", "\tname: walk2roll-prototype")
    yield "bom", "\ufeff" + text
    yield "nul", text.replace("  name: walk2roll-prototype", "  name: walk\0roll")
    yield "crlf", text.replace("\n", "\r\n")
    yield "cr-only", text.replace("\n", "\r")
    yield "u2028-comment", text.replace("# walk2roll default robot", "# walk2roll\u2028default robot")
    yield "huge-key", text.replace("  name: walk2roll-prototype", "  " + "k" * 100000 + ": 1")
    yield "python-tag", text.replace("  name: walk2roll-prototype", "  name: !!python/object:os.system ls")
    yield "set-tag", text.replace("  name: walk2roll-prototype", "  name: !!set {a, b}")
    yield "key-is-list", text.replace("  name: walk2roll-prototype", "  [a]: 1")
    yield "key-is-int", text.replace("  name: walk2roll-prototype", "  1: 1")
    spec = Spec(text)
    for section in [k for k in SCHEMA if (k,) in spec.entries]:
        yield f"section-null:{section}", spec.replace_value((section,), "~")
        yield f"section-list:{section}", spec.replace_value((section,), "[]")
    for mode in ("stop", "roll", "walk"):
        yield f"gait-missing:{mode}", text.replace(f"  {mode}:\n", f"  {mode}x:\n", 1)
    yield "targets-junk", text.replace("targets: {front: 22, rear: 0}", "targets: {front: .nan, rear: 0}")
    yield "targets-huge", text.replace("targets: {front: 22, rear: 0}", "targets: {front: 1" + "0" * 30 + ", rear: 0}")
    yield "targets-hold", text.replace("targets: {front: 22, rear: 0}", "targets: {front: hold, rear: hold}")
    yield "targets-list", text.replace("targets: {front: 22, rear: 0}", "targets: [22, 0]")
    for rng in ("[-90, 180]", "[-90.001, 45]", "[-10, 180.001]", "[0, 45]", "[-10, 0]", "[-10]", "[a, b]",
                "[-10, 45, 50]", "[-1e400, 45]", "[-10, 1" + "0" * 400 + "]"):
        yield f"range:{rng[:20]}", text.replace("    range_deg: [-10, 45]    #", f"    range_deg: {rng}    #", 1)
    yield "mounting-junk", text.replace("    pitch: +x ", "    pitch: +w ")
    yield "mounting-minus", text.replace("    forward: +y", "    forward: -y").replace("    pitch: +x", "    pitch: -x")


def corpus(text: str):
    spec = Spec(text)
    out = []
    for gen in (field_variants(spec), geometry_variants(spec), key_variants(spec), name_variants(text), guard_variants(text),
                size_variants(text), nesting_variants(text), document_variants(text)):
        out += list(gen)
    ids = [i for i, _ in out]
    assert len(ids) == len(set(ids)), "corpus ids must be unique"
    return out


# --- running and compiling ------------------------------------------------------
def run_in_process(path: str, out_dir: str):
    err, std = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        rc = cli.main([path, "-o", out_dir, "-q"])
    return rc, std.getvalue(), err.getvalue()


def check_rejection(vid, path, out_dir, rc, stdout, stderr):
    problems = []
    if os.path.exists(out_dir):
        problems.append("wrote output")
    if stdout:
        problems.append(f"stdout not empty: {stdout[:200]!r}")
    if "Traceback" in stderr:
        problems.append("traceback")
    lines = stderr.splitlines()
    errors = [m for m in map(ERROR_LINE.match, lines) if m and m["path"] == path and not m["msg"].startswith("warning:")]
    if not errors:
        problems.append("no file:line:col error")
    if not lines or not re.match(rf"w2r-codegen: \d+ errors? in {re.escape(path)}; nothing written$", lines[-1]):
        problems.append("no closing summary line")
    return [f"{vid}: rc {rc}: {p}\n{stderr[:600]}" for p in problems]


def _mask(files: dict, source: str) -> tuple:
    # the spec hash and the spec's file name are the only per-variant text
    # that cannot change whether the C++ compiles
    return tuple(re.sub(r"0x[0-9a-fA-F]{8}", "HASH", files[n]).replace(source, "SPEC") for n in CXX_FILES)


def _unity(gen_dir: str) -> str:
    with open(os.path.join(gen_dir, "probe.cpp"), "w") as fh:
        fh.write(PROBE)
    srcs = [MAIN] + sorted(os.path.join(CORE, f) for f in os.listdir(CORE) if f.endswith(".cpp")) + \
        [os.path.join(gen_dir, "w2r_tables.cpp"), os.path.join(gen_dir, "probe.cpp")]
    path = os.path.join(gen_dir, "unity.cpp")
    with open(path, "w") as fh:
        fh.write("".join(f'#include "{s}"\n' for s in srcs))
    return path


def _native_cmd(gen_dir: str, unity: str):
    incs = hil_build.include_dirs(__import__("pathlib").Path(ROOT), __import__("pathlib").Path(gen_dir))
    return [hil_build.CXX] + hil_build.COMMON_FLAGS + [f"-I{d}" for d in incs] + ["-fsyntax-only", unity]


def _avr_flags():
    # The proxy build's own flags (firmware/avr/Makefile), with its generated
    # folder swapped for the variant's.
    r = subprocess.run(["make", "-s", "-C", os.path.join(ROOT, "firmware", "avr"), "--eval",
                        "print-%: ; @echo $($*)", "print-OURFLAGS", "print-GEN"], capture_output=True, text=True, check=True)
    flags, gen = r.stdout.splitlines()
    return [f for f in flags.split() if f != f"-I{gen}"]


# A distinct output that compiled clean is remembered in the shared,
# content-keyed build cache (w2r.hil.build.shared_cache, as the native HIL
# builds are): its key is the compiler, the flags and the bytes of every
# file the translation unit includes (the generated ones and, from one
# `-M` listing per toolchain, main.cpp, the core library, the shim and the
# system headers), so an unchanged tree compiles nothing again and any
# change to a header, a template or the compiler compiles every output.
# Failures are never cached.
CORPUS_CACHE = hil_build.shared_cache() / "codegen-corpus"


def _fixed_inputs_key(cmd, gen_dir: str) -> str:
    """What all outputs of one toolchain share: compiler, flags (the
    variant's folder masked), every included file outside that folder."""
    import hashlib
    dep = subprocess.run([c for c in cmd if c != "-fsyntax-only"][:-1] + ["-M", cmd[-1]],
                         capture_output=True, text=True)
    if dep.returncode != 0:
        return ""          # compiled below, where its error is reported
    version = subprocess.run([cmd[0], "--version"], capture_output=True, text=True).stdout
    h = hashlib.sha256()
    h.update((shutil.which(cmd[0]) or cmd[0]).encode() + b"\0" + version.encode() + b"\0")
    h.update("\0".join(c.replace(gen_dir, "<gen>").replace(ROOT, "<root>") for c in cmd[1:-1]).encode())
    files = dep.stdout.replace("\\\n", " ").split(":", 1)[1].split()
    for f in sorted(set(os.path.realpath(f) for f in files)):
        if os.path.dirname(f) == os.path.realpath(gen_dir):
            continue
        h.update(b"\0" + f.replace(ROOT, "<root>").encode() + b"\0")
        with open(f, "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()


def _output_key(fixed: str, gen_dir: str) -> str:
    import hashlib
    h = hashlib.sha256(fixed.encode())
    for name in sorted(os.listdir(gen_dir)):
        with open(os.path.join(gen_dir, name), "rb") as fh:
            text = fh.read()
        if name == "unity.cpp":          # the list of sources, wherever they are
            text = text.replace(gen_dir.encode(), b"<gen>").replace(ROOT.encode(), b"<root>")
        h.update(b"\0" + name.encode() + b"\0" + text)
    return h.hexdigest()[:24]


def compile_outputs(groups: dict, avr: bool):
    """groups: masked output -> (variant ids, files). Returns failures."""
    avr_flags = _avr_flags() if avr else None
    tmp = tempfile.mkdtemp(prefix="w2r-corpus-")
    jobs = []
    for n, (ids, files) in enumerate(groups.values()):
        gen = os.path.join(tmp, f"g{n}")
        os.makedirs(gen)
        for name, text in files.items():
            with open(os.path.join(gen, name), "w", encoding="utf-8") as fh:
                fh.write(text)
        unity = _unity(gen)
        jobs.append((ids, "native", gen, _native_cmd(gen, unity)))
        if avr:
            jobs.append((ids, "avr", gen, ["avr-g++"] + avr_flags + [f"-I{gen}", "-fsyntax-only", unity]))
    fixed = {}
    for ids, kind, gen, cmd in jobs:
        if kind not in fixed:
            fixed[kind] = _fixed_inputs_key(cmd, gen)

    def run(job):
        ids, kind, gen, cmd = job
        stamp = CORPUS_CACHE / kind / _output_key(fixed[kind], gen) if fixed[kind] else None
        if stamp is not None and stamp.is_file():
            return None
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            return f"{kind} build of {ids[:3]} failed:\n{r.stderr[-1500:]}"
        if stamp is not None:
            stamp.parent.mkdir(parents=True, exist_ok=True)
            stamp.write_text(" ".join(ids[:3]) + "\n")
        return None
    try:
        with ThreadPoolExecutor(max_workers=2) as pool:
            return [f for f in pool.map(run, jobs) if f]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _run_variant(job):
    """One variant through cli.main in this process: (vid, outcome, failures, files)."""
    n, vid, text, tmp = job
    path = os.path.join(tmp, f"v{n}.yaml")
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
    out_dir = os.path.join(tmp, f"out{n}")
    try:
        rc, stdout, stderr = run_in_process(path, out_dir)
    except BaseException as exc:  # noqa: BLE001 - any escape is the defect under test
        return vid, "raised", [f"{vid}: raised {type(exc).__name__}: {exc}"[:400]], None
    if rc == 2:
        return vid, "rejected", check_rejection(vid, path, out_dir, rc, stdout, stderr), None
    if rc != 0:
        return vid, "other", [f"{vid}: exit code {rc}\n{stderr[:600]}"], None
    files = {}
    for name in sorted(os.listdir(out_dir)):
        with open(os.path.join(out_dir, name), encoding="utf-8") as fh:
            files[name] = fh.read()
    shutil.rmtree(out_dir)
    return vid, "accepted", [], _mask(files, os.path.basename(path)) + (files,)


@pytest.mark.slow
def test_corpus(tmp_path, default_spec_text):
    require_tool("g++")
    avr = have_tool("avr-g++") is not None
    variants = corpus(default_spec_text)
    jobs = [(n, vid, text, str(tmp_path)) for n, (vid, text) in enumerate(variants)]
    # two forked workers, each calling the generator in-process variant after variant
    with multiprocessing.get_context("fork").Pool(2) as pool:
        results = pool.map(_run_variant, jobs, chunksize=8)
    failures, groups = [], {}
    counts = collections.Counter()
    for vid, outcome, problems, accepted in results:
        counts[outcome] += 1
        failures += problems
        if accepted is not None:
            *key, files = accepted
            groups.setdefault(tuple(key), ([], files))[0].append(vid)
    failures += compile_outputs(groups, avr)
    rejected, accepted = counts["rejected"], counts["accepted"]
    print(f"\ncodegen corpus: {len(variants)} variants, {rejected} rejected cleanly (exit 2, file:line:col, nothing "
          f"written), {accepted} accepted -> {len(groups)} distinct outputs compiled with -Werror "
          f"(native HIL flags{' and avr-g++' if avr else '; avr-g++ absent'})")
    assert not failures, f"{len(failures)} of {len(variants)} variants broke the contract:\n\n" + "\n\n".join(failures[:25])
    assert len(variants) >= 300 and rejected > 100 and accepted > 30


SAMPLE = ("guard:0:", "nest-flow:900", "alias-self", "laughs:10^7", "value:imu.timeout_s=0.001",
          "counter-name:theta_G", "state-name:Bä", "states:255", "guard:26:", "bom")


@pytest.mark.slow
def test_corpus_sample_through_the_real_cli(tmp_path, default_spec_text):
    """The in-process runs above stand for the command: a sample, as a user runs it."""
    variants = corpus(default_spec_text)
    for n, prefix in enumerate(SAMPLE):
        vid, text = next(v for v in variants if v[0].startswith(prefix))
        path = tmp_path / f"s{n}.yaml"
        path.write_text(text, encoding="utf-8")
        out = tmp_path / f"o{n}"
        r = subprocess.run([sys.executable, "-m", "w2r.codegen.cli", str(path), "-o", str(out), "-q"],
                           capture_output=True, text=True)
        in_proc = run_in_process(str(path), str(tmp_path / f"p{n}"))
        assert (r.returncode, r.stdout, r.stderr) == in_proc, vid
        if r.returncode == 2:
            assert not check_rejection(vid, str(path), str(out), r.returncode, r.stdout, r.stderr)
        else:
            assert r.returncode == 0 and sorted(os.listdir(out)) == sorted(["w2r_config.h", "w2r_gait.h", "w2r_tables.cpp",
                                                                           "w2r_protocol.h", "w2r_protocol.py"]), vid


def _tree(v):
    from w2r.codegen.yamlsrc import LList, LMap
    if isinstance(v, LMap):
        return ("map", v.pos_self, [(k, v.keypos(k), v.pos(k), _tree(x)) for k, x in v.items()])
    if isinstance(v, LList):
        return ("list", v.pos_self, [(v.pos(i), _tree(x)) for i, x in enumerate(v)])
    return (type(v).__name__, repr(v))


def _spread(variants):
    """One variant of every kind the corpus makes, and of every shape of
    value it puts in a field (digits folded: 100.0001 and 2.5 are one shape
    to a YAML scanner): each thing the composers could read differently,
    once. (Every 7th variant, as before, took 171 documents through PyYAML's
    pure-Python composer, 2/3 of them a number in another field, and left
    out 28 of the 52 kinds: aliases, merge keys, BOM, CRLF, tabs, tags.)"""
    seen = {}
    for vid, text in variants:
        kind, _, rest = vid.partition(":")
        shape = re.sub(r"\d+", "9", rest.split("=", 1)[1]) if "=" in rest else ""
        seen.setdefault((kind, shape), (vid, text))
    return list(seen.values())


@pytest.mark.slow
def test_libyaml_path_builds_what_pyyaml_builds(default_spec_text, monkeypatch):
    """yamlsrc composes with libyaml where it can (20x faster) and with
    PyYAML's Python composer otherwise: on a spread of the corpus (unicode
    names, aliases, block scalars, flow and block styles, errors of every
    kind) both give the same values, positions and diagnostics."""
    from w2r.codegen import yamlsrc

    class Diag:
        def __init__(self):
            self.seen = []

        def error(self, pos, msg):
            self.seen.append((pos, msg))

    def load(text):
        d = Diag()
        return _tree(yamlsrc.load(text, d)), d.seen
    variants = _spread(corpus(default_spec_text)) + [("default", default_spec_text)]
    fast = [v for v in variants if yamlsrc._compose_fast(v[1]) is not yamlsrc._SLOW]
    assert len(fast) > len(variants) // 2
    got = {vid: load(text) for vid, text in variants}
    monkeypatch.setattr(yamlsrc, "_compose_fast", lambda text: yamlsrc._SLOW)
    for vid, text in variants:
        assert load(text) == got[vid], vid
