"""`w2r-codegen` run inside the test process: the generator's real entry
point, ``w2r.codegen.cli.main(argv)``, with stdout and stderr captured, as
the ``subprocess.CompletedProcess`` that running the console script would
have given.

A fresh interpreter per run costs about 125 ms of CPU, nearly all start-up
and imports; the run itself about 13 ms (issue 11). Tests about the
generator's outcome (exit status, messages, files) use this; tests about
the process (console script, Ctrl-C, --help, packaging) keep the process.
tests/test_codegen_runs.py shows both give the same returncode, stdout and
stderr."""
import contextlib
import io
import os
import subprocess
import sys
import warnings

from w2r.codegen import cli

# What a fresh interpreter starts with (no -W, no PYTHONWARNINGS): shown on
# stderr unless ignored here. Without them pytest's own filters would apply
# (a warning the user sees would go to pytest's summary instead of stderr).
# Under `python -m w2r.codegen.cli` that module is __main__, whose
# DeprecationWarnings are shown.
_FRESH_FILTERS = (
    ("default", DeprecationWarning, "w2r.codegen.cli"),
    ("ignore", DeprecationWarning, ""),
    ("ignore", PendingDeprecationWarning, ""),
    ("ignore", ImportWarning, ""),
    ("ignore", ResourceWarning, ""),
)


def codegen(*args, cwd=None, env=None):
    """Run ``w2r-codegen ARGS`` in this process; cwd and env as for
    subprocess.run (env replaces the whole environment), both restored
    afterwards. An exception escaping main (a traceback for the user)
    propagates and fails the test, with what the run printed attached."""
    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    with _cwd(cwd), _environ(env), warnings.catch_warnings(), \
            contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        warnings.resetwarnings()
        for action, category, module in _FRESH_FILTERS:
            warnings.filterwarnings(action, category=category, module=module, append=True)
        warnings.showwarning = _show_on_stderr
        try:
            code = cli.main(argv)
        except SystemExit as exc:       # argparse (usage, --help, --version)
            code = exc.code
        except Exception as exc:
            exc.add_note(f"w2r-codegen {' '.join(argv)} raised; it had printed\n--- stdout\n{out.getvalue()}"
                         f"--- stderr\n{err.getvalue()}")
            raise
        status = exit_status(code, err)
    return subprocess.CompletedProcess(["w2r-codegen", *argv], status, out.getvalue(), err.getvalue())


def _show_on_stderr(message, category, filename, lineno, file=None, line=None):
    # as the interpreter prints one; pytest's recorder would take it otherwise
    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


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
