"""Ctrl-C in every verb of every tool: one line on stderr, exit 130, no
traceback, no partial output file.

Each test starts the real command in its own process group and sends SIGINT
to the whole group, as a terminal does on Ctrl-C, once the command is
provably past start-up and at work: blocked reading an input that is a FIFO
(the test holds the writing end open and writes nothing), waiting on a
serial port that never answers, or having spent CPU time on a long run.
Waits are bounded hang guards, never timed asserts.
"""
import os
import signal
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "gait.yaml")
REC = os.path.join(ROOT, "hil", "recordings")
TOOLS = {"w2r-codegen": "w2r.codegen.cli", "w2r-host": "w2r.host.cli", "w2r-hil": "w2r.hil.cli",
         "w2r-design": "w2r.codegen.design.cli"}
HANG_S = 120


def start(tool, *args, cwd=ROOT):
    return subprocess.Popen([sys.executable, "-m", TOOLS[tool], *map(str, args)], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                            text=True, start_new_session=True)


def ctrl_c(proc):
    assert proc.poll() is None, f"the command ended before Ctrl-C: {proc.communicate()}"
    os.killpg(proc.pid, signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=HANG_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise
    return proc.returncode, out, err


def assert_interrupted(tool, rc, err, verb=""):
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert rc == 130, err
    assert "interrupted" in lines[0]
    assert lines[0].startswith(tool if verb != "monitor" else "monitor:")


def until(pred, what):
    end = time.monotonic() + HANG_S
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


class Fifo:
    """A named pipe the command reads and nobody ever writes to: we hold its
    writing end open from the start (O_RDWR, which Linux allows on a FIFO),
    so the command's read() blocks in the middle of its work (its imports
    and argument parsing done) rather than seeing the end of an empty
    FIFO, as a FIFO without a writer now reads (host/inputs.py)."""

    def __init__(self, path):
        self.path = str(path)
        os.mkfifo(self.path)
        self.fd = os.open(self.path, os.O_RDWR | os.O_NONBLOCK)

    def wait_reader(self, proc):
        def opened():
            if proc.poll() is not None:
                raise AssertionError(f"the command ended early: {proc.communicate()}")
            fds = f"/proc/{proc.pid}/fd"
            try:
                return any(os.readlink(os.path.join(fds, n)) == self.path for n in os.listdir(fds))
            except OSError:      # an fd closed while we looked
                return False
        until(opened, f"a reader on {self.path}")
        time.sleep(0.2)   # let its read() block

    def close(self):
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def cpu_seconds(pid):
    with open(f"/proc/{pid}/stat") as fh:
        f = fh.read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def leftovers(folder, before):
    return sorted(set(os.listdir(folder)) - set(before))


# ------------------------------------------------------------ w2r-codegen
def test_codegen_ctrl_c_writes_none_of_the_outputs(tmp_path, monkeypatch):
    out = tmp_path / "gen"
    # The layout cache's entry for this spec is a FIFO: the generator blocks
    # reading it, after validating and rendering, with the outputs about to
    # be written. (An output that is a FIFO is refused before any work:
    # tests/test_output_paths.py.)
    from w2r.codegen import load_spec
    cache = tmp_path / "cache"
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    (cache / "w2r" / "layouts").mkdir(parents=True)
    fifo = Fifo(cache / "w2r" / "layouts" / f"{load_spec(SPEC).spec_hash:08x}.json")
    diagram = tmp_path / "g.mmd"
    p = start("w2r-codegen", SPEC, "-o", out, "--diagram", diagram)
    try:
        fifo.wait_reader(p)
        rc, so, se = ctrl_c(p)
    finally:
        fifo.close()
    assert_interrupted("w2r-codegen", rc, se)
    assert sorted(os.listdir(tmp_path)) == ["cache"]


# ------------------------------------------------------------ w2r-host
@pytest.mark.parametrize("verb", ["analyze", "plot"])
def test_host_log_verbs(tmp_path, verb):
    fifo = Fifo(tmp_path / "log.csv")
    extra = ["-o", tmp_path / "x.png"] if verb == "plot" else []
    p = start("w2r-host", verb, fifo.path, *extra, "--spec", SPEC) if verb == "analyze" else \
        start("w2r-host", verb, fifo.path, *extra)
    try:
        fifo.wait_reader(p)
        rc, so, se = ctrl_c(p)
    finally:
        fifo.close()
    assert_interrupted("w2r-host", rc, se)
    assert so == "" and os.listdir(tmp_path) == ["log.csv"]


def test_host_decode(tmp_path):
    fifo = Fifo(tmp_path / "cap.raw")
    p = start("w2r-host", "decode", fifo.path, "--csv", tmp_path / "out.csv")
    try:
        fifo.wait_reader(p)
        rc, so, se = ctrl_c(p)
    finally:
        fifo.close()
    assert_interrupted("w2r-host", rc, se)
    assert os.listdir(tmp_path) == ["cap.raw"]


@pytest.mark.parametrize("verb", [["monitor", "--plain"], ["monitor"], ["send", "roll"],
                                  ["get", "pid.front.kp"], ["set", "pid.front.kp", "0.2"]])
def test_host_port_verbs_on_a_silent_port(tmp_path, verb):
    master, slave = os.openpty()
    port = os.ttyname(slave)
    csv = tmp_path / "log.csv"
    extra = ["--csv", csv] if verb[0] == "monitor" else []
    p = start("w2r-host", verb[0], port, *verb[1:], "--spec", SPEC, "--timeout", "30", *extra)
    try:
        os.set_blocking(master, False)
        got = bytearray()

        def asked():
            if p.poll() is not None:
                raise AssertionError(f"ended early: {p.communicate()}")
            try:
                got.extend(os.read(master, 4096))
            except BlockingIOError:
                pass
            return len(got) > 0     # its identify request: it is waiting for an answer
        until(asked, "the identify request")
        rc, so, se = ctrl_c(p)
    finally:
        os.close(master)
        os.close(slave)
    assert_interrupted("w2r-host", rc, se, verb[0])
    assert not csv.exists()


# ------------------------------------------------------------ w2r-hil
@pytest.fixture(scope="module")
def built(tmp_path_factory):
    # The first native build must not be what Ctrl-C interrupts here (the
    # build cache is shared, so a run in this process builds it as well).
    from cli_runs import hil_run
    out = tmp_path_factory.mktemp("hilbuild") / "o.csv"
    r = hil_run("--imu", os.path.join(REC, "upright.csv"), "--csv", out, "--duration", "0.2", "--quiet", cwd=ROOT)
    assert r.returncode == 0, r.stderr


def test_hil_run_long(tmp_path, built):
    out = tmp_path / "out.csv"
    p = start("w2r-hil", "run", "--imu", os.path.join(REC, "roll.csv"), "--loop", "--duration", "3600",
              "--csv", out)
    def replaying():
        # the firmware's library is loaded (start-up is over) and the run has
        # spent CPU beyond it
        if p.poll() is not None:
            return True
        with open(f"/proc/{p.pid}/maps") as fh:
            if "libw2r_hil.so" not in fh.read():
                return False
        if loaded_at[0] is None:
            loaded_at[0] = cpu_seconds(p.pid)
        return cpu_seconds(p.pid) > loaded_at[0] + 0.3
    loaded_at = [None]
    until(replaying, "the run to be under way")
    rc, so, se = ctrl_c(p)
    assert_interrupted("w2r-hil", rc, se)
    assert os.listdir(tmp_path) == []


@pytest.mark.slow
def test_hil_run_reading_the_recording(tmp_path, built):
    # A recording is a regular file (a pipe is refused: issue 13), so the
    # read is held up by size: ~60 MB of samples, Ctrl-C once it is under way.
    rows = [ln for ln in open(os.path.join(REC, "roll.csv")).read().splitlines() if ln and ln[0] != "#"]
    header, body = rows[0], rows[1:]
    rec = tmp_path / "rec.csv"
    with open(rec, "w") as f:
        f.write(header + "\n")
        for k in range(120):
            t0 = k * 8.5
            f.write("".join("%.6f,%s\n" % (t0 + float(r.split(",", 1)[0]), r.split(",", 1)[1]) for r in body))
    p = start("w2r-hil", "run", "--imu", rec, "--csv", tmp_path / "out.csv")
    until(lambda: p.poll() is not None or cpu_seconds(p.pid) > 0.3, "the recording to be read")
    rc, so, se = ctrl_c(p)
    assert_interrupted("w2r-hil", rc, se)
    assert os.listdir(tmp_path) == ["rec.csv"]


def test_hil_serve(tmp_path, built):
    link = tmp_path / "tty"
    p = start("w2r-hil", "serve", "--imu", os.path.join(REC, "roll.csv"), "--loop", "--link", link)
    line = p.stdout.readline()
    assert line.startswith("serial device: "), p.communicate()
    rc, so, se = ctrl_c(p)
    assert_interrupted("w2r-hil", rc, se)
    assert not os.path.lexists(link)


# ------------------------------------------------------------ w2r-design
def children(pid):
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return [int(c) for c in fh.read().split()]
    except OSError:
        return []


@pytest.mark.slow
def test_design_search(tmp_path):
    p = start("w2r-design", "search", "-n", "500000", "-o", tmp_path / "d.csv", "--plot", tmp_path / "p.png")

    def evaluating():
        # its workers are forked and each has spent CPU on a chunk of designs
        # (so its start-up is over) while the parent is still drawing more
        if p.poll() is not None:
            return True
        if len(os.sched_getaffinity(0)) < 2:      # one core: no workers, all in the parent
            return cpu_seconds(p.pid) > 2.5
        kids = children(p.pid)
        try:
            return len(kids) >= 2 and all(cpu_seconds(k) >= 0.1 for k in kids)
        except OSError:         # a worker ended between the two reads
            return False
    until(evaluating, "the search to be under way")
    rc, so, se = ctrl_c(p)
    assert_interrupted("w2r-design", rc, se)
    assert os.listdir(tmp_path) == []


def test_design_contour(tmp_path):
    # matplotlib is imported only once contour is drawing (the analysis is
    # done): a SIGINT then lands in the middle of the figure.
    p = start("w2r-design", "contour", SPEC, "-o", tmp_path / "c.png")

    def drawing():
        if p.poll() is not None:
            raise AssertionError(f"ended early: {p.communicate()}")
        with open(f"/proc/{p.pid}/maps") as fh:
            return "matplotlib" in fh.read()
    until(drawing, "contour to start drawing")
    rc, so, se = ctrl_c(p)
    assert_interrupted("w2r-design", rc, se)
    assert os.listdir(tmp_path) == []


DURING_A_FINALISER = r"""
import os, signal, sys
# When the command imports MODULE (it is past start-up and at work), a
# Ctrl-C lands inside a finaliser, where Python would only print "Exception
# ignored in ..." and go on: as one that lands in an import's module-lock
# callback does.
# Or (HOW "translated") a library turns the interrupt into its own error.
class Finaliser:
    def __del__(self):
        signal.raise_signal(signal.SIGINT)
        for _ in range(3):      # the handler runs here, inside __del__
            pass
HOW, MODULE = sys.argv[1:3]
class At:
    def find_spec(self, name, path=None, target=None):
        if name == MODULE:
            sys.meta_path.remove(self)
            if HOW == "finaliser":
                Finaliser()     # dropped at once: its __del__ runs now
            else:
                try:
                    signal.raise_signal(signal.SIGINT)
                    for _ in range(3):
                        pass
                except KeyboardInterrupt as e:
                    raise ImportError("cannot import " + name) from e
        return None
sys.meta_path.insert(0, At())
import runpy
sys.argv = sys.argv[3:]
runpy.run_module(sys.argv[0], run_name="__main__", alter_sys=True)
"""


@pytest.mark.parametrize("how", ["finaliser", "translated"])
@pytest.mark.parametrize("tool, module, args", [
    ("w2r-codegen", "jinja2", ["gait.yaml", "-o", "{tmp}/gen"]),
    ("w2r-design", "matplotlib.pyplot", ["contour", "gait.yaml", "-o", "{tmp}/c.png"]),
])
def test_ctrl_c_inside_a_finaliser_or_translated_still_stops_the_command(tmp_path, tool, module, args, how):
    # Seen as a flaky test_design_contour: the Ctrl-C landed in an import's
    # module-lock callback, and the command printed "Exception ignored in"
    # with a traceback and went on to write its file.
    argv = [a.format(tmp=tmp_path) for a in args]
    r = subprocess.run([sys.executable, "-c", DURING_A_FINALISER, how, module, TOOLS[tool], *argv], cwd=ROOT,
                       capture_output=True, text=True, timeout=HANG_S)
    assert_interrupted(tool, r.returncode, r.stderr)
    assert os.listdir(tmp_path) == []


THROUGH_EXEC = r"""
import sys
# When the tool imports MODULE, a Ctrl-C lands in code that exec() runs from
# a string, as dataclasses and namedtuple build their methods (CPython runs
# it through PyRun_StringFlags): the KeyboardInterrupt comes out of it into
# the import.
MODULE = sys.argv[1]
class At:
    def find_spec(self, name, path=None, target=None):
        if name == MODULE:
            sys.meta_path.remove(self)
            exec("import signal\nsignal.raise_signal(signal.SIGINT)\nfor _ in range(3):\n    pass\n", {})
        return None
sys.meta_path.insert(0, At())
import runpy
sys.argv = sys.argv[2:]
runpy.run_module(sys.argv[0], run_name="__main__", alter_sys=True)
"""


@pytest.mark.parametrize("tool, module, args", [
    ("w2r-codegen", "jinja2", ["gait.yaml", "-o", "{tmp}/gen"]),
    pytest.param("w2r-design", "matplotlib.pyplot", ["contour", "gait.yaml", "-o", "{tmp}/c.png"],
                 marks=pytest.mark.slow),     # a contour plot first: over 1 s
])
def test_ctrl_c_out_of_exec_code_exits_130_under_python_m(tmp_path_factory, tool, module, args):
    # Seen as test_design_contour ending killed by SIGINT (-2) after its one
    # line: `python -m` (how the tests and `make demo` start the tools)
    # took the caught interrupt for an unhandled one.
    probe, out = tmp_path_factory.mktemp("probe"), tmp_path_factory.mktemp("out")
    (probe / "w2r_exec_probe.py").write_text(THROUGH_EXEC)
    argv = [a.format(tmp=out) for a in args]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(probe), os.environ.get("PYTHONPATH")])))
    r = subprocess.run([sys.executable, "-m", "w2r_exec_probe", module, TOOLS[tool], *argv], cwd=ROOT,
                       capture_output=True, text=True, timeout=HANG_S, env=env)
    assert_interrupted(tool, r.returncode, r.stderr)
    assert os.listdir(out) == []


TEARDOWN = r"""
import atexit, os, signal, sys, time
# registered first, so it runs last: in the interpreter's teardown, after
# the command has said its outcome (what a late Ctrl-C at a terminal hits)
atexit.register(lambda: (os.kill(os.getpid(), signal.SIGINT), time.sleep(0.2)))
import runpy
sys.argv = [sys.argv[1]] + sys.argv[2:]
runpy.run_module(sys.argv[0], run_name="__main__", alter_sys=True)
"""


@pytest.mark.parametrize("tool, args", [
    ("w2r-codegen", ["gait.yaml", "-o", "{tmp}/gen", "-q"]),
    pytest.param("w2r-design", ["contour", "gait.yaml", "-o", "{tmp}/c.png"], marks=pytest.mark.slow),
    ("w2r-hil", ["run", "--imu", "hil/recordings/upright.csv", "--duration", "1", "--csv", "{tmp}/o.csv"]),
    # after a LocalCluster: distributed's and multiprocessing's atexit hooks run before this one
    pytest.param("w2r-design", ["tune", "gait.yaml", "--trials", "2", "--scenario", "flat", "--duration", "5",
                                "--workers", "2", "-o", "{tmp}/t.yaml"], marks=pytest.mark.slow),
])
def test_ctrl_c_in_the_teardown_after_the_outcome_changes_nothing(tmp_path, tool, args):
    # A Ctrl-C that lands once the command has finished (its files written,
    # its outcome said) but before the process is gone: the exit status and
    # the output stay those of the finished command, with no traceback.
    argv = [a.format(tmp=tmp_path) for a in args]
    r = subprocess.run([sys.executable, "-c", TEARDOWN, TOOLS[tool], *argv], cwd=ROOT, capture_output=True,
                       text=True, timeout=HANG_S)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "KeyboardInterrupt" not in r.stderr, r.stderr
    assert r.stderr == "", r.stderr
    assert os.listdir(tmp_path)


FINALISER_PROBE = """
import sys, time
from w2r.codegen.cli_common import Terminated, guard
KIND = {"term": Terminated, "int": KeyboardInterrupt}[sys.argv[1]]
class Doomed:
    def __del__(self):
        raise KIND()      # the signal's exception, raised inside a finaliser
def fn(argv):
    Doomed()
    for _ in range(1000):
        time.sleep(0.01)
    return 0
sys.exit(guard("probe", fn))
"""


@pytest.mark.parametrize("kind,status,line", [("term", 143, "probe: terminated (SIGTERM)\n"),
                                              ("int", 130, "probe: interrupted\n")])
def test_a_signal_landing_in_a_finaliser_is_delivered_as_that_signal(kind, status, line):
    """Python only prints an exception a finaliser raises; the guard delivers
    it again, and a SIGTERM that lands there stays a SIGTERM (it came back
    as a Ctrl-C, exit 130, under a loaded CI machine)."""
    r = subprocess.run([sys.executable, "-c", FINALISER_PROBE, kind], capture_output=True, text=True, timeout=60)
    assert (r.returncode, r.stderr, r.stdout) == (status, line, "")
