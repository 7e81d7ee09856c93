"""A tool's real command-line entry point run inside the test process, as
the ``subprocess.CompletedProcess`` that running it as a process
(``subprocess.run(..., capture_output=True, text=True)``) would have given.

A fresh interpreter per run costs most of a run's CPU in start-up and
imports (``w2r-host plot`` about 0.5 s, matplotlib each time; issue 11);
in-process the imports are paid once per pytest worker. Tests about a
tool's outcome (exit status, messages, files) use ``run_main``; tests about
the process itself (console scripts, Ctrl-C and signals, terminals and
ptys, serial ports, packaging) keep the process. tests/test_inproc.py and
tests/test_codegen_runs.py show both give the same returncode, stdout and
stderr.

What makes it the process's outcome and not an approximation:
- the status is what ``sys.exit(main(argv))`` exits with: None is 0, an
  integer its low byte, anything else is printed on stderr and is 1; a
  SystemExit raised inside (argparse's usage errors, --help, --version)
  is caught the same way;
- output is captured at the file descriptors: fds 0, 1 and 2 point at
  temporary files during the run and sys.stdin/stdout/stderr are fresh
  text streams on them, so what is written through sys.__stderr__, a C
  extension or a child process is caught too, ``isatty()`` is False as
  under ``capture_output=True``, and ``fileno()`` works; the streams are
  buffered, and the bytes encoded and decoded, as a child's on pipes and
  subprocess's text mode would (universal newlines included);
- stdin is empty (as ``stdin=DEVNULL``) unless text is given;
- cwd and env (env replaces the whole environment, as for subprocess.run)
  are set for the run and restored afterwards, also on failure; sys.argv is
  the program's;
- the warning filters are a fresh interpreter's, and a warning is printed
  on stderr rather than collected by pytest;
- an exception escaping main is what a user would see as a traceback: it
  propagates and fails the test, with what the run had printed attached.
"""
import contextlib
import functools
import io
import locale
import os
import subprocess
import sys
import tempfile
import warnings


def run_main(main, argv, cwd=None, env=None, stdin=None, prog=None):
    """``main(argv)`` in this process; returns a CompletedProcess whose args
    are ``[prog, *argv]`` (prog: the console script's name, default the
    module of ``main``)."""
    argv = [os.fspath(a) if isinstance(a, os.PathLike) else str(a) for a in argv]
    prog = prog or main.__module__
    cap = _Captured(stdin)
    try:
        with _cwd(cwd), _environ(env), cap, _fresh_warnings(main.__module__), _argv([prog, *argv]):
            try:
                code = main(argv)
            except SystemExit as exc:
                code = exc.code
            status = exit_status(code, sys.stderr)
    except BaseException as exc:
        if not isinstance(exc, (KeyboardInterrupt, SystemExit)) and cap.stdout is not None:
            exc.add_note(f"{prog} {' '.join(argv)} raised; it had printed\n--- stdout\n{cap.stdout}"
                         f"--- stderr\n{cap.stderr}")
        raise
    return subprocess.CompletedProcess([prog, *argv], status, cap.stdout, cap.stderr)


def exit_status(code, stderr) -> int:
    """The status a process ending in ``sys.exit(code)`` reports to its
    parent: None is 0, an integer is taken modulo 256 (the low byte the
    kernel keeps), anything else is printed to stderr and is 1."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code % 256
    print(code, file=stderr)
    return 1


def _pipe_encoding():
    # what subprocess decodes a text-mode pipe with
    return "utf-8" if sys.flags.utf8_mode else locale.getencoding()


def _child_encoding():
    """(encoding, stdout errors, stderr errors) of a child interpreter's
    standard streams when they are not a terminal, in the run's environment."""
    enc, errors = _pipe_encoding(), None
    given = os.environ.get("PYTHONIOENCODING")
    if given:
        name, _, errors = given.partition(":")
        enc = name or enc
    return enc, errors or "strict", errors or "backslashreplace"


class _Captured:
    """fds 0, 1, 2 on temporary files for the block; afterwards ``stdout``
    and ``stderr`` hold the text a parent reading the pipes with text=True
    gets (None until then)."""

    def __init__(self, stdin):
        self._stdin = stdin
        self._decode_as = _pipe_encoding()     # the test process's, as its environment is now
        self.stdout = self.stderr = None

    def __enter__(self):
        self._enc, out_errors, err_errors = _child_encoding()
        for s in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__):
            _flush(s)
        self._files = [tempfile.TemporaryFile() for _ in range(3)]
        if self._stdin:
            self._files[0].write(self._stdin.encode(self._enc))
            self._files[0].seek(0)
        self._saved_fds = [os.dup(fd) for fd in (0, 1, 2)]
        self._saved = (sys.stdin, sys.stdout, sys.stderr)
        for fd, f in enumerate(self._files):
            os.dup2(f.fileno(), fd)
        # Buffered as a child's streams on pipes are (stdout in blocks of the
        # pipe's size, stderr by line; neither with PYTHONUNBUFFERED), so
        # writes through Python and straight to the fd come out in the
        # child's order.
        unbuffered = bool(os.environ.get("PYTHONUNBUFFERED"))

        def stream(fd, errors, line):
            raw = io.FileIO(fd, "w", closefd=False)
            if unbuffered:
                return io.TextIOWrapper(raw, encoding=self._enc, errors=errors, write_through=True)
            return io.TextIOWrapper(io.BufferedWriter(raw, _pipe_block()), encoding=self._enc, errors=errors,
                                    line_buffering=line)
        self._streams = (
            io.TextIOWrapper(io.BufferedReader(io.FileIO(0, "r", closefd=False)), encoding=self._enc),
            stream(1, out_errors, False),
            stream(2, err_errors, True),
        )
        sys.stdin, sys.stdout, sys.stderr = self._streams
        return self

    def __exit__(self, et, ev, tb):
        # Whatever the tool did to sys.stdout (set it to None after a broken
        # pipe, say), the streams that were there before come back.
        for s in (*self._streams, sys.__stdout__, sys.__stderr__):
            _flush(s)
        sys.stdin, sys.stdout, sys.stderr = self._saved
        for fd, saved in enumerate(self._saved_fds):
            os.dup2(saved, fd)
            os.close(saved)
        texts = []
        for f in self._files[1:]:
            f.seek(0)
            data = f.read().decode(self._decode_as)
            texts.append(data.replace("\r\n", "\n").replace("\r", "\n"))   # as subprocess's text mode
        for f in self._files:
            f.close()
        self.stdout, self.stderr = texts
        return False


@functools.cache
def _pipe_block():
    # the buffer size open() gives a stream on a pipe (its st_blksize)
    r, w = os.pipe()
    try:
        size = os.fstat(w).st_blksize
        return size if size > 1 else io.DEFAULT_BUFFER_SIZE
    finally:
        os.close(r)
        os.close(w)


def _flush(stream):
    try:
        if stream is not None:
            stream.flush()
    except (OSError, ValueError):
        pass


# What a fresh interpreter starts with (no -W, no PYTHONWARNINGS). Under
# `python -m MODULE` that module is __main__, whose DeprecationWarnings are
# shown.
def _fresh_filters(module):
    return (
        ("default", DeprecationWarning, module),
        ("ignore", DeprecationWarning, ""),
        ("ignore", PendingDeprecationWarning, ""),
        ("ignore", ImportWarning, ""),
        ("ignore", ResourceWarning, ""),
    )


@contextlib.contextmanager
def _fresh_warnings(module):
    # Changing the filters invalidates every module's "already shown"
    # registry, so a warning shown once per process is shown once per run.
    with warnings.catch_warnings():
        warnings.resetwarnings()
        for action, category, mod in _fresh_filters(module):
            warnings.filterwarnings(action, category=category, module=mod, append=True)
        warnings.showwarning = _show_on_stderr
        yield


def _show_on_stderr(message, category, filename, lineno, file=None, line=None):
    # as the interpreter prints one; pytest's recorder would take it otherwise
    file = sys.stderr if file is None else file
    try:
        file.write(warnings.formatwarning(message, category, filename, lineno, line))
    except OSError:
        pass


@contextlib.contextmanager
def _argv(argv):
    old = sys.argv
    sys.argv = argv
    try:
        yield
    finally:
        sys.argv = old


@contextlib.contextmanager
def _cwd(cwd):
    if cwd is None:
        yield
        return
    old = os.getcwd()
    os.chdir(cwd)
    try:
        yield
    finally:
        os.chdir(old)


@contextlib.contextmanager
def _environ(env):
    if env is None:
        yield
        return
    old = dict(os.environ)
    os.environ.clear()
    os.environ.update({str(k): str(v) for k, v in env.items()})
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(old)
