"""bench/bench_mutation.py writes its mutants into a scratch copy of the
tree, never into the checkout (an interrupted run once left a guards.py
mutant in a worktree, one `git commit -a` from main): the copy holds the
checkout's files, a copy left by an interrupted run is replaced, and every
process of a run imports w2r from the copy, so the mutant the tests and the
CLIs they start see is the copy's."""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import bench_mutation  # noqa: E402  (bench/ is not a package)
from toolchains import require_tool  # noqa: E402

PROBE = ("import w2r.codegen.guards as g, w2r.host.framing as f, w2r.hil.build as b\n"
         "print(g.__file__); print(f.__file__); print(b.__file__); print(getattr(g, 'W2R_MUT_PROBE', None))\n")


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_the_copy_holds_the_checkout_and_an_interrupted_copy_is_replaced(tmp_path):
    tree = tmp_path / "tree"
    bench_mutation.copy_tree(str(tree))
    tracked = subprocess.run(["git", "ls-files", "codegen", "host"], cwd=ROOT, check=True, capture_output=True,
                             text=True).stdout.split()
    assert len(tracked) > 10
    for rel in tracked:
        assert _sha(tree / rel) == _sha(ROOT / rel), rel
    # what a SIGKILLed run leaves: a mutant in the copy, and litter
    (tree / "codegen" / "guards.py").write_text("mutant = 1\n")
    (tree / "left_over.txt").write_text("x")
    bench_mutation.copy_tree(str(tree))
    assert _sha(tree / "codegen" / "guards.py") == _sha(ROOT / "codegen" / "guards.py")
    assert not (tree / "left_over.txt").exists()


def test_every_process_of_a_run_imports_w2r_from_the_copy(tmp_path):
    tree = tmp_path / "tree"
    bench_mutation.copy_tree(str(tree))
    guards = tree / "codegen" / "guards.py"
    guards.write_text(guards.read_text() + "\nW2R_MUT_PROBE = 'the copy'\n")
    before = _sha(ROOT / "codegen" / "guards.py")
    env = dict(os.environ, W2R_MUT_TREE=str(tree),
               PYTHONPATH=os.pathsep.join([str(ROOT / "bench" / "mut_site"), os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-c", PROBE], cwd=tree, env=env, capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr, r.stderr
    g, f, b, probe = r.stdout.split("\n")[:4]
    assert Path(g) == guards and Path(f) == tree / "host" / "framing.py" and Path(b) == tree / "hil" / "build.py"
    assert probe == "the copy"
    # without the run's environment the checkout's own files, untouched
    plain = {k: v for k, v in os.environ.items() if k != "W2R_MUT_TREE"}
    r = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT, env=plain, capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.split("\n")[0] == str(ROOT / "codegen" / "guards.py"), r.stderr
    assert r.stdout.split("\n")[3] == "None" and _sha(ROOT / "codegen" / "guards.py") == before


def test_a_mutant_is_equivalent_only_if_its_object_code_is_the_originals(tmp_path):
    """mutate_firmware's equivalence: a clamp's bound moved where both
    branches give the same value compiles to the same bytes; a real change
    does not (each compiler of EQUIV_COMPILERS found here)."""
    require_tool("g++")
    import mutate_firmware
    src = tmp_path / "clamp.cpp"

    def code(body):
        src.write_text("int lower(int v, int lo) { return %s; }\n" % body)
        return mutate_firmware.optimised_objects(src, [], tmp_path / "o")
    original = code("v < lo ? lo : v")
    assert original and None not in original.values()
    assert code("v <= lo ? lo : v") == original        # at v == lo both give lo
    changed = code("v > lo ? lo : v")
    assert all(changed[c] != original[c] for c in original)


# clang-19 -O2's IR of extern "C" int32_t w2r_probe(int32_t v, int32_t lo,
# int32_t hi) { return v < lo ? lo : v > hi ? hi : v; } (clamp32's body)
_CLAMP = """define dso_local noundef i32 @w2r_probe(i32 noundef %0, i32 noundef %1, i32 noundef %2) local_unnamed_addr #0 {
  %4 = icmp slt i32 %0, %1
  %5 = tail call i32 @llvm.smin.i32(i32 %0, i32 %2)
  %6 = select i1 %4, i32 %1, i32 %5
  ret i32 %6
}
"""


def _clamp32(v, lo, hi):
    return lo if v < lo else hi if v > hi else v


def test_z3_proves_an_equivalent_clamp_and_refutes_a_real_change():
    """bench/ir_smt.py, mutate_firmware's proof for a mutant inside a pure
    helper: the same clamp with its test and select turned round (other IR,
    same function) is proven; `<=` at the lower bound differs where lo > hi,
    `hi + 1` wherever v > hi, and the counterexample z3 gives does tell them
    apart; a mutant undefined (nsw overflow) where the original is defined
    is not equivalent, even when the wrapped values agree; a loop or a call
    is declined, not proven."""
    import ir_smt
    turned = _CLAMP.replace("icmp slt i32 %0, %1", "icmp sge i32 %0, %1").replace(
        "select i1 %4, i32 %1, i32 %5", "select i1 %4, i32 %5, i32 %1")
    assert turned != _CLAMP
    assert ir_smt.prove(_CLAMP, turned, "w2r_probe") == ("proven", None)
    # v <= lo ? lo : ... (clang: icmp sgt, the select turned round)
    at_lo = turned.replace("icmp sge i32 %0, %1", "icmp sgt i32 %0, %1")
    plus_one = _CLAMP.replace("%5 = tail call i32 @llvm.smin.i32(i32 %0, i32 %2)",
                              "%h = add nsw i32 %2, 1\n  %g = icmp sgt i32 %0, %2\n  %5 = select i1 %g, i32 %h, i32 %0")
    mutants = {"at_lo": (at_lo, lambda v, lo, hi: lo if v <= lo else hi if v > hi else v),
               "plus_one": (plus_one, lambda v, lo, hi: lo if v < lo else hi + 1 if v > hi else v)}
    for name, (ir, c_semantics) in mutants.items():
        verdict, where = ir_smt.prove(_CLAMP, ir, "w2r_probe")
        assert verdict == "differs", (name, verdict, where)
        args = dict(kv.split(" = ") for kv in where.split(", "))
        v, lo, hi = (int(args[f"arg{i}"]) for i in range(3))
        assert _clamp32(v, lo, hi) != c_semantics(v, lo, hi), (name, where)
    # x + 1 - 1 with nsw: the same wrapped value, but poison at INT32_MAX
    ident = "define i32 @w2r_probe(i32 %0) {\n  ret i32 %0\n}\n"
    round_trip = "define i32 @w2r_probe(i32 %0) {\n  %2 = add nsw i32 %0, 1\n  %3 = add nsw i32 %2, -1\n  ret i32 %3\n}\n"
    verdict, where = ir_smt.prove(ident, round_trip, "w2r_probe")
    assert verdict == "differs" and where == "arg0 = 2147483647", where
    assert ir_smt.prove(round_trip, ident, "w2r_probe") == ("proven", None)  # the other way round it refines
    call = _CLAMP.replace("tail call i32 @llvm.smin.i32", "tail call i32 @some_helper")
    assert ir_smt.prove(_CLAMP, call, "w2r_probe")[0] == "declined"
    loop = ("define i32 @w2r_probe(i32 %0) {\n  br label %2\n2:\n  %3 = phi i32 [ %0, %1 ], [ %4, %2 ]\n"
            "  %4 = add i32 %3, 1\n  br label %2\n}\n")
    assert ir_smt.prove(ident, loop, "w2r_probe")[0] == "declined"


def test_a_helper_is_found_and_wrapped_for_the_proof():
    """mutate_firmware's pure helpers: a function at namespace scope of
    scalar arguments holds the line, and its probe unit closes the
    namespaces and calls it by its qualified name; a method or a helper of
    a struct argument is no helper."""
    import mutate_firmware
    src = ("#include <stdint.h>\nnamespace w2r {\nnamespace {\n"
           "int32_t clamp32(int32_t v, int32_t lo, int32_t hi) { return v < lo ? lo : v > hi ? hi : v; }\n"
           "int16_t cap_for(int32_t k, int32_t term_cap) {\n    if (k <= 0) return 8191;\n    return 1;\n}\n"
           "int32_t twice(const Gain& g) { return 2; }\n"
           "}  // namespace\nvoid Pid::reset() {\n    i_q20_ = 0;\n}\n}  // namespace w2r\n")
    assert mutate_firmware.helper_at(src, 4)[0] == "clamp32"
    assert [mutate_firmware.helper_at(src, n)[0] for n in (5, 6, 7, 8)] == ["cap_for"] * 4
    assert mutate_firmware.helper_at(src, 9) is None and mutate_firmware.helper_at(src, 12) is None
    unit = mutate_firmware.helper_unit(src, mutate_firmware.helper_at(src, 6))
    assert unit.endswith('}\n}\nextern "C" int16_t w2r_probe(int32_t k, int32_t term_cap) '
                         '{ return w2r::cap_for(k, term_cap); }\n')
    assert "twice" not in unit and "reset" not in unit


@pytest.mark.slow
def test_z3_compares_what_a_method_leaves_in_its_object():
    """ir_smt on a method (mutate_firmware's proof for a mutant inside one,
    such as Pid::configure's window clamp): the object and the argument it
    reads are memory of any contents; the mutant is equivalent when it
    leaves every byte of them as the original does. A window clamped with
    `n == 0 ? 1 : min(n, 4)` and with `n < 2 ? 1 : min(n, 4)`, stored at
    byte 5 and 10^6 divided by it at byte 8, is proven; storing at byte 6
    instead, or the clamp at 3, is not."""
    import ir_smt

    def method(cond, at="5", cap="4"):
        return ("define void @m(ptr noundef nonnull align 4 dereferenceable(12) %0, "
                "ptr noundef nonnull readonly dereferenceable(1) %1) {\n"
                "  %3 = load i8, ptr %1, align 1\n"
                f"  %4 = {cond}\n"
                f"  %5 = tail call i8 @llvm.umin.i8(i8 %3, i8 {cap})\n"
                "  %6 = select i1 %4, i8 1, i8 %5\n"
                f"  %7 = getelementptr inbounds i8, ptr %0, i64 {at}\n"
                "  store i8 %6, ptr %7, align 1\n"
                "  %8 = zext i8 %6 to i32\n"
                "  %9 = udiv i32 1000000, %8\n"
                "  %10 = getelementptr inbounds i8, ptr %0, i64 8\n"
                "  store i32 %9, ptr %10, align 4\n"
                "  ret void\n}\n")
    original = method("icmp eq i8 %3, 0")
    assert ir_smt.prove(original, method("icmp ult i8 %3, 2"), "m") == ("proven", None)
    assert ir_smt.prove(original, method("icmp ult i8 %3, 2", at="6"), "m")[0] == "differs"
    assert ir_smt.prove(original, method("icmp ult i8 %3, 2", cap="3"), "m")[0] == "differs"


def test_the_ir_check_leaves_out_only_what_the_original_does_not_build():
    """A test program clang cannot build for avr (fake_board.h's 1 << 20
    buffer) is left out of that target's IR comparison, not a reason to stop
    the run; every pair the original builds must still match, and a mutant
    that no longer builds where the original did is no match."""
    import mutate_firmware
    base = {"core.cpp": {("-O2", "x86_64"): "a", ("-O2", "avr"): "b"},
            "test.cpp": {("-O2", "x86_64"): "t", ("-O2", "avr"): None}}
    same = {"core.cpp": {("-O2", "x86_64"): "a", ("-O2", "avr"): "b"},
            "test.cpp": {("-O2", "x86_64"): "t", ("-O2", "avr"): None}}
    assert mutate_firmware.same_ir(base, same) == ["-O2"]
    moved = {**same, "test.cpp": {("-O2", "x86_64"): "t2", ("-O2", "avr"): None}}
    assert mutate_firmware.same_ir(base, moved) == []
    broken = {**same, "core.cpp": {("-O2", "x86_64"): "a", ("-O2", "avr"): None}}
    assert mutate_firmware.same_ir(base, broken) == []
