"""Mutation score of the guard compiler, the unit conversions, the frame
decoder and the spec validation (cosmic-ray), and of the firmware core's
safety, PID and homing code (bench/mutate_firmware.py). Not part of `make test`.

    python bench/bench_mutation.py [--only guards,units,framing,validate] [--no-firmware]
                                   [--every validate=3,framing=1] [--survivors FILE]

For each Python file cosmic-ray (PyPI, `pip install -e '.[bench]'`) makes
its mutants (core operators; of the comparison and arithmetic replacements
only the one-step ones: < <= > >= flipped at the boundary, == / != swapped,
+ - and * / swapped and so on; the other 10 replacements of every operator
are mostly crashes that any test kills), applies each to the file, runs the
tests that cover that file, and restores it. The file it mutates is in a
scratch copy of the tree (the checkout's files, committed or not, copied
afresh for each file scored), never the checkout's own: w2r is imported from
the copy by every process of the run (bench/mut_site/sitecustomize.py), so
a run stopped at any point, SIGKILL included, leaves no mutant where it
could be committed, and a resumed session (W2R_MUT_KEEP) starts from a clean
copy. The checkout's file is hashed before and after each file's run: a
change (an edit or a merge meanwhile) is reported, the figures being the
copy's. A test run is a fork
of one warm interpreter (pytest and the libraries imported once, the w2r
modules imported fresh from the mutated file in each child), so a mutant
costs its tests, not an interpreter start. validate.py has ~2200 mutants:
--every NAME=N keeps every Nth of that file's (deterministic, in file
order; the default keeps every 3rd of validate.py's, all of the others'). Hypothesis runs
derandomised, so every mutant meets the same examples.

Prints one row per file: mutants, killed, survived, score; the survivors
(file:line, operator) go to --survivors (default: stderr). Target: >= 90 %
killed in each file, every survivor either killed by a test or explained
as equivalent. Runs one test process at a time (the machine is shared).
"""
from __future__ import annotations

import os
import socket
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

TARGETS = {
    # file: the tests that cover it (and nothing slower)
    "guards": ("codegen/guards.py", ["tests/test_codegen_guards.py", "tests/test_guard_differential.py",
                                     "tests/test_codegen_invalid.py"]),
    "units": ("codegen/units.py", ["tests/test_codegen_rounding.py"]),
    "framing": ("host/framing.py", ["tests/test_host_framing.py"]),
    # (test_codegen_corpus and test_spec_extends cover it too, at 30-70 s a run)
    "validate": ("codegen/validate.py", ["tests/test_codegen_invalid.py", "tests/test_codegen_bounds.py", "tests/test_codegen_guards.py",
                                         "tests/test_codegen_rounding.py", "tests/test_modes.py",
                                         "tests/test_tunables.py::test_invalid_tunables"]),
}

CHILD_TIMEOUT_S = 60     # a mutant's test run; cosmic-ray's own time-out is twice this

# one-step replacements kept; every other ReplaceBinaryOperator_* /
# ReplaceComparisonOperator_* is skipped
KEEP_BINARY = {("Add", "Sub"), ("Sub", "Add"), ("Mul", "Div"), ("Div", "Mul"), ("FloorDiv", "Div"),
               ("Mod", "FloorDiv"), ("Pow", "Mul"), ("LShift", "RShift"), ("RShift", "LShift"),
               ("BitAnd", "BitOr"), ("BitOr", "BitAnd"), ("BitXor", "BitOr")}
KEEP_COMPARE = {("Lt", "LtE"), ("LtE", "Lt"), ("Gt", "GtE"), ("GtE", "Gt"), ("Eq", "NotEq"), ("NotEq", "Eq"),
                ("Lt", "Gt"), ("Gt", "Lt"), ("LtE", "GtE"), ("GtE", "LtE"),
                ("Is", "IsNot"), ("IsNot", "Is"), ("In", "NotIn"), ("NotIn", "In")}


# --------------------------------------------------------------- client side
def client(sock_path: str) -> int:
    """cosmic-ray's test command: ask the warm server for one test run."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(sock_path)
    s.sendall(b"run\n")
    reply = s.makefile().readline().strip()
    return int(reply) if reply.lstrip("-").isdigit() else 3


# --------------------------------------------------------------- server side
def serve(sock_path: str, module: str, tests: list) -> None:
    """Import pytest, its plugins and the libraries once (a collect-only
    pass); fork a child per request that imports w2r and the test modules
    afresh (the mutated file on disk) and runs the tests: about 0.3 s of
    pytest per mutant instead of 1.5 s for a new interpreter."""
    import importlib.util
    import signal
    import time

    import pytest
    tree = os.getcwd()      # the scratch copy (run_target)
    assert os.environ.get("W2R_MUT_TREE") == tree and not tree.startswith(ROOT + os.sep) and tree != ROOT
    sys.path.insert(0, os.path.join(tree, "tests"))
    # no entry-point plugins but Hypothesis's; no assertion rewriting (a
    # failure is all a mutant run needs to know); the suite's addopts aside
    args = ["-q", "-x", "-p", "_hypothesis_pytestplugin", "-p", "mutation_profile", "-p", "no:cacheprovider",
            "--assert=plain", "-o", "addopts=", *tests]
    devnull = os.open(os.devnull, os.O_WRONLY)
    saved = os.dup(1)
    os.dup2(devnull, 1)
    pytest.main(args + ["--collect-only"])
    os.dup2(saved, 1)
    import w2r.codegen
    import w2r.host
    for pkg in (w2r.codegen, w2r.host):     # mut_site's redirect took: else no mutant would be seen
        assert os.path.realpath(pkg.__file__).startswith(os.path.realpath(tree) + os.sep), pkg.__file__
    ours = ("conftest", "toolchains", "cli_runs", "codegen_runs", "inproc", "twin_fixture")

    def purge():
        for name in list(sys.modules):
            if name.startswith(("w2r", "test_")) or name in ours:
                del sys.modules[name]
    purge()
    pyc = importlib.util.cache_from_source(os.path.join(tree, module))
    if os.path.exists(sock_path):
        os.unlink(sock_path)    # left by an interrupted run
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    srv.bind(sock_path)
    srv.listen(1)
    print("ready", flush=True)
    while True:
        conn, _ = srv.accept()
        if conn.makefile().readline().strip() != "run":
            conn.close()
            break
        try:
            os.unlink(pyc)      # never a stale compiled copy of the original (or of a mutant)
        except OSError:
            pass
        pid = os.fork()
        if pid == 0:
            srv.close()
            os.setpgid(0, 0)    # its compilers too, for the time-out below
            sys.dont_write_bytecode = True
            os.dup2(devnull, 1)
            os.dup2(devnull, 2)
            signal.signal(signal.SIGINT, signal.default_int_handler)
            os._exit(int(pytest.main(args)))
        # a mutant that loops forever is killed by the time-out (killed, as
        # cosmic-ray counts a time-out); the server must answer before
        # cosmic-ray's own time-out gives up on the client
        deadline = time.monotonic() + CHILD_TIMEOUT_S
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                rc = os.waitstatus_to_exitcode(status)
                break
            if time.monotonic() > deadline:
                try:
                    os.killpg(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                os.waitpid(pid, 0)
                rc = 124
                break
            time.sleep(0.02)
        try:
            conn.sendall(f"{rc}\n".encode())
        except OSError:
            pass
        conn.close()
    srv.close()


# ------------------------------------------------------------- orchestration
def _filter(db_path: str, every: int) -> None:
    """Skip the many-step replacements, and all but every Nth mutant (as
    cosmic-ray's own filters do: a SKIPPED result)."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult
    with use_db(db_path, WorkDB.Mode.open) as db:
        items = sorted(db.pending_work_items, key=lambda w: (str(w.mutations[0].module_path), w.mutations[0].start_pos,
                                                             w.mutations[0].operator_name, w.mutations[0].occurrence))
        skip, n = [], 0
        for w in items:
            op = w.mutations[0].operator_name
            kind, _, pair = op.rpartition("/")[2].partition("_")
            if kind in ("ReplaceBinaryOperator", "ReplaceComparisonOperator"):
                a, _, b = pair.partition("_")
                if (a, b) not in (KEEP_BINARY if kind == "ReplaceBinaryOperator" else KEEP_COMPARE):
                    skip.append(w.job_id)
                    continue
            n += 1
            if (n - 1) % every:
                skip.append(w.job_id)
        db.set_multiple_results(skip, WorkResult(output="filtered", worker_outcome=WorkerOutcome.SKIPPED))


def _results(db_path: str):
    """(path, line, operator, test outcome, diff) of every mutant run."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome
    with use_db(db_path, WorkDB.Mode.open) as db:
        return [(str(w.mutations[0].module_path), w.mutations[0].start_pos[0], w.mutations[0].operator_name,
                 r.test_outcome.value if r.test_outcome else "", r.diff) for w, r in db.completed_work_items
                if r.worker_outcome != WorkerOutcome.SKIPPED]


def copy_tree(dest: str) -> None:
    """The checkout's files (tracked, and untracked but not ignored: the
    tests being written) into dest, replacing what a previous or interrupted
    run left there."""
    import shutil
    import subprocess
    if os.path.exists(dest):
        shutil.rmtree(dest)
    names = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                           capture_output=True).stdout.decode().split("\0")
    for rel in filter(None, names):
        src = os.path.join(ROOT, rel)
        if os.path.isfile(src):     # a deleted, not yet committed file is listed too
            os.makedirs(os.path.dirname(os.path.join(dest, rel)), exist_ok=True)
            shutil.copy2(src, os.path.join(dest, rel))


def _digest(path: str) -> str:
    import hashlib
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def run_target(name: str, tmp: str, every: dict, survivors_out) -> tuple:
    import subprocess
    import time
    module, tests = TARGETS[name]
    before = _digest(os.path.join(ROOT, module))
    tree = os.path.join(tmp, "tree")
    copy_tree(tree)
    py = sys.executable
    cr = os.path.join(os.path.dirname(py), "cosmic-ray")
    sock = os.path.join(tmp, f"{name}.sock")
    cfg = os.path.join(tmp, f"{name}.toml")
    db = os.path.join(tmp, f"{name}.sqlite")
    with open(cfg, "w") as fh:
        fh.write(f'[cosmic-ray]\nmodule-path = "{module}"\ntimeout = 120.0\nexcluded-modules = []\n'
                 f'test-command = "{py} {os.path.abspath(__file__)} --client {sock}"\n'
                 '[cosmic-ray.distributor]\nname = "local"\n')
    env = dict(os.environ, W2R_MUT_TREE=tree, PYTEST_DISABLE_PLUGIN_AUTOLOAD="1",
               PYTHONPATH=os.pathsep.join([os.path.join(HERE, "mut_site"), HERE, os.environ.get("PYTHONPATH", "")]))
    if not os.path.exists(db):     # else: resume the session (W2R_MUT_KEEP)
        subprocess.run([cr, "init", cfg, db], cwd=tree, check=True, capture_output=True, env=env)
        _filter(db, every.get(name, 1))
    server = subprocess.Popen([py, os.path.abspath(__file__), "--serve", sock, module, *tests], cwd=tree,
                              stdout=subprocess.PIPE, text=True, env=env)
    assert server.stdout.readline().strip() == "ready"
    try:
        # the original passes its tests: otherwise every mutant would count as killed
        assert client(sock) == 0, f"{module}: its tests fail without a mutant"
        t0 = time.monotonic()
        subprocess.run([cr, "exec", cfg, db], cwd=tree, check=True, capture_output=True, env=env)
        wall = time.monotonic() - t0
    finally:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(sock)
        s.sendall(b"stop\n")
        s.close()
        server.wait(timeout=60)
    if _digest(os.path.join(ROOT, module)) != before:
        # never this run's doing (it writes the copy only): an edit or a merge
        # meanwhile; the figures are the copy's, from the start of the run
        print(f"bench_mutation: {module} in the checkout changed during its run (an edit or a merge?): "
              "these figures are for the file as it was when the run started", file=sys.stderr)
    rows = _results(db)
    killed = sum(1 for r in rows if r[3] == "killed")
    survived = [r for r in rows if r[3] == "survived"]
    other = len(rows) - killed - len(survived)     # incompetent (the mutant does not even import)
    for path, line, op, _, diff in sorted(survived, key=lambda r: (r[1], r[2])):
        print(f"SURVIVED {path}:{line} {op.rpartition('/')[2]}", file=survivors_out)
        for d in (diff or "").splitlines():
            if d.startswith(("-", "+")) and not d.startswith(("---", "+++")):
                print(f"    {d}", file=survivors_out)
    return module, len(rows), killed, len(survived), other, wall


def main(argv=None) -> int:
    import argparse
    import tempfile
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", default=",".join(TARGETS))
    ap.add_argument("--every", default="validate=3", help="NAME=N,...: every Nth mutant of that file")
    ap.add_argument("--no-firmware", action="store_true")
    ap.add_argument("--survivors", help="write the survivors here (default: stderr)")
    args = ap.parse_args(argv)
    every = {}
    for item in filter(None, args.every.split(",")):
        name, _, n = item.partition("=")
        if name not in TARGETS or not n.isdigit() or int(n) < 1:
            ap.error(f"--every {item!r}: expected NAME=N with NAME one of {', '.join(TARGETS)} and N >= 1")
        every[name] = int(n)
    out = open(args.survivors, "w", buffering=1) if args.survivors else sys.stderr
    # equivalent: found by object code for the firmware (mutate_firmware.py);
    # cosmic-ray has no such test, so "-" for the Python files
    print("| file | mutants | killed | survived | equivalent | incompetent | score | wall s |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory(prefix="w2r-mut-") as tmp:
        if os.environ.get("W2R_MUT_KEEP"):
            tmp = os.environ["W2R_MUT_KEEP"]
        for name in args.only.split(","):
            module, n, k, s, o, wall = run_target(name, tmp, every, out)
            score = 100.0 * k / (k + s) if k + s else 0.0
            label = module + (f" (every {every[name]}th mutant)" if every.get(name, 1) > 1 else "")
            print(f"| {label} | {n} | {k} | {s} | - | {o} | {score:.1f} % | {wall:.0f} |", flush=True)
    if not args.no_firmware:
        sys.path.insert(0, HERE)
        import mutate_firmware
        mutate_firmware.main(["--table-rows"], out)
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--client":
        sys.exit(client(sys.argv[2]))
    if len(sys.argv) > 3 and sys.argv[1] == "--serve":
        serve(sys.argv[2], sys.argv[3], sys.argv[4:])
        sys.exit(0)
    sys.exit(main())
