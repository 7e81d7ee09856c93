"""`w2r-codegen` run inside the test process: the generator's real entry
point, ``w2r.codegen.cli.main(argv)``, through the one in-process runner
(tests/inproc.py), as the ``subprocess.CompletedProcess`` that running the
console script would have given.

A fresh interpreter per run costs about 125 ms of CPU, nearly all start-up
and imports; the run itself about 13 ms (issue 11). Tests about the
generator's outcome (exit status, messages, files) use this; tests about
the process (console script, Ctrl-C, --help, packaging) keep the process.
tests/test_codegen_runs.py shows both give the same returncode, stdout and
stderr."""
from inproc import run_main
from w2r.codegen import cli


def codegen(*args, cwd=None, env=None):
    """Run ``w2r-codegen ARGS`` in this process; cwd and env as for
    subprocess.run (env replaces the whole environment), both restored
    afterwards. An exception escaping main (a traceback for the user)
    propagates and fails the test, with what the run printed attached."""
    return run_main(cli.main, args, cwd=cwd, env=env, prog="w2r-codegen")


__all__ = ["codegen"]
