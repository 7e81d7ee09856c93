"""Progress bars on long work: drawn on a terminal (stderr a pty), never in
piped or captured output, and erased by Ctrl-C, which still ends the
command with its one line and exit 130. Through the real command lines.

The waits are bounded hang guards; nothing here depends on wall time."""
import fcntl
import os
import pty
import re
import signal
import struct
import subprocess
import sys
import termios
import threading
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REC = os.path.join(ROOT, "hil", "recordings")
HANG_S = 300
ESC = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


class OnTerminal:
    """A command whose stderr is a pseudo-terminal (as in a shell) and whose
    stdout is a pipe; what the terminal received is collected in ``screen``."""

    def __init__(self, argv, env=None):
        master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
        env = dict(os.environ if env is None else env, TERM="xterm-256color")
        env.pop("FORCE_COLOR", None)
        self.proc = subprocess.Popen([sys.executable, "-m", *argv], cwd=ROOT, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=slave, env=env, start_new_session=True)
        os.close(slave)
        self.master, self._bytes, self._lock = master, bytearray(), threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        while True:
            try:
                chunk = os.read(self.master, 65536)
            except OSError:          # EIO: the last writer closed the pty
                return
            if not chunk:
                return
            with self._lock:
                self._bytes += chunk

    @property
    def screen(self):
        with self._lock:
            return self._bytes.decode("utf-8", "replace")

    def wait_for(self, text):
        end = time.monotonic() + HANG_S
        while text not in self.screen:
            if self.proc.poll() is not None and text not in self.screen:
                self._reader.join(5)
                if text in self.screen:
                    return
                raise AssertionError(f"ended without showing {text!r}: {self.screen[-2000:]!r}")
            if time.monotonic() > end:
                raise AssertionError(f"timed out waiting for {text!r}")
            time.sleep(0.05)

    def finish(self):
        try:
            out, _ = self.proc.communicate(timeout=HANG_S)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            raise
        self._reader.join(10)
        os.close(self.master)
        return self.proc.returncode, out.decode()


def piped(argv, env=None):
    return subprocess.run([sys.executable, "-m", *argv], cwd=ROOT, capture_output=True, text=True,
                          timeout=HANG_S, env=env)


def after_last_escape(screen):
    """What stays on the terminal after the bar was erased: the text behind
    the last cursor or erase sequence."""
    return ESC.split(screen)[-1].replace("\r", "")


def interrupt(term):
    """Ctrl-C to the tool on the terminal: exit 130, no traceback; (the
    lines left on the terminal after the bar, its stdout)."""
    os.killpg(term.proc.pid, signal.SIGINT)
    rc, stdout = term.finish()
    assert rc == 130, term.screen
    assert "Traceback" not in term.screen
    return after_last_escape(term.screen).strip().splitlines(), stdout


@pytest.mark.slow
def test_first_build_and_a_long_hil_run_show_progress_on_a_terminal_only(tmp_path):
    # An empty build cache: this run builds the firmware natively first.
    env = dict(os.environ, W2R_HIL_CACHE=str(tmp_path / "cache"))
    argv = ["w2r.hil.cli", "run", "--imu", os.path.join(REC, "roll.csv"), "--loop", "--duration", "60"]
    term = OnTerminal(argv + ["--csv", str(tmp_path / "tty.csv")], env=env)
    term.wait_for("native build of the firmware")
    term.wait_for("s robot time")
    rc, out = term.finish()
    assert rc == 0, term.screen
    screen = term.screen
    assert re.search(r"\d+/\d+ steps", screen) and "/60.0 s robot time" in screen
    assert "Traceback" not in screen
    # The bars are gone at the end; the results (stdout) are the same as piped.
    assert after_last_escape(screen).strip() == ""
    p = piped(argv + ["--csv", str(tmp_path / "pipe.csv")], env=env)
    assert p.returncode == 0, p.stderr
    assert "\x1b" not in p.stdout + p.stderr and "robot time" not in p.stderr and p.stderr == ""
    assert out == p.stdout.replace(str(tmp_path / "pipe.csv"), str(tmp_path / "tty.csv"))
    assert (tmp_path / "tty.csv").read_bytes() == (tmp_path / "pipe.csv").read_bytes()


def test_ctrl_c_during_the_hil_run_progress_is_one_line_exit_130(tmp_path):
    out = tmp_path / "out.csv"
    term = OnTerminal(["w2r.hil.cli", "run", "--imu", os.path.join(REC, "roll.csv"), "--loop",
                       "--duration", "3600", "--csv", str(out)])
    term.wait_for("s robot time")
    lines, stdout = interrupt(term)
    assert lines == ["w2r-hil: interrupted"]
    assert stdout == "" and os.listdir(tmp_path) == []


def test_ctrl_c_during_the_build_progress_leaves_no_half_built_library(tmp_path):
    cache = tmp_path / "cache"
    term = OnTerminal(["w2r.hil.cli", "run", "--imu", os.path.join(REC, "roll.csv"), "--csv",
                       str(tmp_path / "out.csv")], env=dict(os.environ, W2R_HIL_CACHE=str(cache)))
    term.wait_for("native build of the firmware")
    lines, stdout = interrupt(term)
    assert lines == ["w2r-hil: interrupted"]
    assert stdout == "" and not (tmp_path / "out.csv").exists()
    # the rendered tables and the model may stay (complete, content-keyed); no library, no temporary
    assert not list(cache.glob("*/libw2r_hil.so")) and not list(cache.glob(".tmp-*"))


@pytest.mark.slow
def test_design_search_shows_progress_on_a_terminal_only(tmp_path):
    argv = ["w2r.codegen.design.cli", "search", "-n", "1500", "--seed", "3"]
    term = OnTerminal(argv + ["-o", str(tmp_path / "tty.csv")])
    term.wait_for("evaluating J1, J2")
    rc, out = term.finish()
    assert rc == 0, term.screen
    assert "drawing designs (Algorithm 1)" in term.screen and "/1500 designs" in term.screen
    assert after_last_escape(term.screen).strip() == ""
    p = piped(argv + ["-o", str(tmp_path / "pipe.csv")])
    assert p.returncode == 0 and p.stderr == "" and "\x1b" not in p.stdout
    assert out == p.stdout.replace("pipe.csv", "tty.csv")
    assert (tmp_path / "tty.csv").read_bytes() == (tmp_path / "pipe.csv").read_bytes()


def test_ctrl_c_during_the_design_search_progress(tmp_path):
    term = OnTerminal(["w2r.codegen.design.cli", "search", "-n", "500000", "-o", str(tmp_path / "d.csv")])
    term.wait_for("designs")
    lines, stdout = interrupt(term)
    assert len(lines) == 1 and lines[0].startswith("w2r-design: interrupted")
    assert stdout == "" and os.listdir(tmp_path) == []


@pytest.mark.parametrize("tty", [False, True])
def test_progress_helper_draws_only_on_a_terminal(tty):
    from w2r.codegen.progress import enabled, progress
    if tty:
        reader, writer = pty.openpty()
    else:
        reader, writer = os.pipe()
    stream = os.fdopen(writer, "w")
    try:
        assert enabled(stream) is tty
        with progress("work", total=3, unit="parts", stream=stream) as advance:
            advance()
            advance(to=3)
    finally:
        stream.close()
    got = b""
    while True:
        try:
            chunk = os.read(reader, 65536)
        except OSError:      # EIO: the pty's writer is closed and all was read
            break
        if not chunk:
            break
        got += chunk
    os.close(reader)
    got = got.decode()
    assert ("work" in got and "3/3 parts" in got) is tty
    assert ("\x1b" in got) is tty


@pytest.mark.slow
def test_plot_shows_a_spinner_on_a_terminal_only(tmp_path):
    log = tmp_path / "run.csv"
    r = piped(["w2r.hil.cli", "run", "--imu", os.path.join(REC, "roll.csv"), "--csv", str(log), "--quiet"])
    assert r.returncode == 0, r.stderr
    term = OnTerminal(["w2r.host.cli", "plot", str(log), "-o", str(tmp_path / "tty.png")])
    rc, out = term.finish()
    assert rc == 0, term.screen
    assert "plotting run.csv to tty.png" in term.screen
    assert after_last_escape(term.screen).strip() == ""
    p = piped(["w2r.host.cli", "plot", str(log), "-o", str(tmp_path / "pipe.png")])
    assert p.returncode == 0 and p.stderr == "" and "\x1b" not in p.stdout
    assert out == p.stdout.replace("pipe.png", "tty.png")
