"""Helpers (no tests) shared by the host tests: running the real CLI as a user would, and
waiting on files/processes with generous timeouts (never timing asserts)."""
import os
import subprocess
import sys
import time

from inproc import run_main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "gait.yaml")

# The verbs that only read and write files run through w2r-host's real
# entry point in this process (tests/inproc.py: the same status, stdout and
# stderr as the process, tests/test_inproc.py): a process each costs about
# 0.5 s of CPU for plot (matplotlib's import), 0.1 s for analyze. monitor,
# send, get, set and ports open or list serial ports, wait in real time, or
# handle signals and terminals: those stay processes.
FILE_VERBS = frozenset({"decode", "analyze", "plot"})


def cli(*args):
    return [sys.executable, "-m", "w2r.host.cli", *map(str, args)]


def verb_of(args):
    """The verb of a w2r-host command line (the top level has no option
    taking a value, so it is the first word not starting with -)."""
    return next((str(a) for a in args if not str(a).startswith("-")), None)


def run(*args, timeout=60, cwd=None, env=None):
    """`w2r-host ARGS` in ROOT (or cwd) as a CompletedProcess. timeout only
    bounds a process: the file verbs run here and do not wait on anything.
    env: the process's whole environment (default this one's)."""
    if verb_of(args) in FILE_VERBS:
        from w2r.host.cli import main
        return run_main(main, args, cwd=cwd or ROOT, env=env, prog="w2r-host")
    return subprocess.run(cli(*args), capture_output=True, text=True, timeout=timeout, cwd=cwd or ROOT, env=env)


class Background:
    """A CLI process whose output goes to files: a pipe nobody reads while
    the test waits would fill up and stall the monitor's --plain output."""

    def __init__(self, args, cwd=None):
        import tempfile
        self._out = tempfile.TemporaryFile("w+", encoding="utf-8")
        self._err = tempfile.TemporaryFile("w+", encoding="utf-8")
        self.proc = subprocess.Popen(cli(*args), stdout=self._out, stderr=self._err, text=True,
                                     cwd=cwd or ROOT)

    def poll(self):
        return self.proc.poll()

    @property
    def returncode(self):
        return self.proc.returncode

    def send_signal(self, sig):
        self.proc.send_signal(sig)

    def kill(self):
        self.proc.kill()
        self.proc.wait()

    def output(self):
        self._out.seek(0)
        self._err.seek(0)
        return self._out.read(), self._err.read()

    def communicate(self, timeout=60):
        self.proc.wait(timeout=timeout)
        return self.output()


def start(*args, cwd=None):
    return Background(args, cwd=cwd)


def wait_for(pred, timeout=60.0, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def csv_rows(path):
    if not os.path.exists(path):
        return 0
    with open(path, encoding="utf-8") as fh:
        return max(0, sum(1 for x in fh if not x.startswith("#")) - 1)   # the record, the header


def read_csv(path):
    import csv
    with open(path, encoding="utf-8", newline="") as fh:
        rows = list(csv.reader(x for x in fh if not x.startswith("#")))   # after the log's record
    return rows[0], rows[1:]


def summary(stderr):
    """Numbers of the monitor's closing line (frames, CRC errors, lost...)."""
    import re
    line = [ln for ln in stderr.splitlines() if ln.startswith("monitor:")][-1]
    nums = dict((k.replace(" ", "_"), int(v)) for v, k in re.findall(
        r"(\d+) (telemetry rows|frames|CRC errors|lost|dropped on device|reconnects)", line))
    return nums


class Terminal:
    """A w2r-host command on a terminal (a pty) of COLUMNS x LINES, as a user
    runs the live view: its output is drained all the time (rich redraws
    continuously and would block on a full pty) and kept, ANSI codes
    removed, with arrival times so a test can ask what showed after a mark.
    stderr goes to a file (err_path) or nowhere; close() returns it."""

    _ANSI = None

    def __init__(self, args, columns=120, lines=40, err_path=None, cwd=None):
        import pty
        import re
        import threading
        if Terminal._ANSI is None:
            Terminal._ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")
        self.master, slave = pty.openpty()
        self.chunks = []      # (monotonic time, text)
        self._lock = threading.Lock()
        self._err = open(err_path, "w+") if err_path else None
        self.proc = subprocess.Popen(
            cli(*args), stdin=slave, stdout=slave, stderr=self._err or subprocess.DEVNULL, cwd=cwd or ROOT,
            env=dict(os.environ, COLUMNS=str(columns), LINES=str(lines), TERM="xterm"))
        os.close(slave)
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self):
        while True:
            try:
                data = os.read(self.master, 65536)
            except OSError:
                return
            if not data:
                return
            with self._lock:
                self.chunks.append((time.monotonic(), Terminal._ANSI.sub("", data.decode(errors="replace"))))

    def text(self, since=0.0):
        """Everything shown (since a time.monotonic() mark)."""
        with self._lock:
            return "".join(d for t, d in self.chunks if t >= since)

    def wait(self, what, since=0.0, timeout=60.0):
        """The arrival time of the output in which `what` first showed after
        `since`; fails with the last screenful if it does not within timeout."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self._lock:
                seen = ""
                for t, d in self.chunks:
                    if t < since:
                        continue
                    seen += d
                    if what in seen:
                        return t
            if self.proc.poll() is not None:
                break
            time.sleep(0.02)
        raise AssertionError(f"{what!r} did not show within {timeout:g} s; output: {self.text(since)[-2000:]!r}")

    def send(self, keys):
        os.write(self.master, keys.encode() if isinstance(keys, str) else keys)

    def quit(self, timeout=30):
        """Press q; the exit status."""
        self.send("q")
        return self.proc.wait(timeout=timeout)

    def close(self, sig=None):
        """Stop the command (sig, else kill) if it still runs; its stderr."""
        import signal
        if self.proc.poll() is None:
            self.proc.send_signal(sig or signal.SIGKILL)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        os.close(self.master)
        if self._err is None:
            return ""
        self._err.seek(0)
        text = self._err.read()
        self._err.close()
        return text
