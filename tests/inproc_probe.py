"""A command-line main (no tests) doing what a capture of sys.stdout and
sys.stderr alone would miss or get wrong: tests/test_inproc.py runs it
through inproc.run_main and as this script, and compares.

    python tests/inproc_probe.py WHAT [ARG]
"""
import json
import os
import subprocess
import sys
import warnings


def probe(argv):
    what = argv[0]
    if what == "streams":
        print("stdout", sys.stdout.isatty(), sys.stderr.isatty(), os.isatty(0), os.isatty(1), os.isatty(2))
        print("stderr", file=sys.stderr)
        sys.__stderr__.write("through sys.__stderr__\n")
        sys.__stderr__.flush()
        os.write(2, b"straight to fd 2\n")
        os.write(1, b"straight to fd 1\n")
        subprocess.run([sys.executable, "-c", "import sys; print('child stdout'); print('child stderr', "
                        "file=sys.stderr)"], check=True)
        sys.stdout.flush()
        sys.stdout.buffer.write("bytes, CRLF and CR\r\nnon-ASCII \u00e4\u20ac\rend\n".encode("utf-8"))
        print(f"stdin {sys.stdin.read()!r}", file=sys.stderr)
        return None
    if what == "return":          # sys.exit(main(argv)) with main returning this
        return json.loads(argv[1])
    if what == "raise":           # SystemExit raised inside main, as argparse does
        print("before the exit")
        raise SystemExit(json.loads(argv[1]))
    if what == "warn":
        for _ in range(2):        # shown once per location, as by a fresh interpreter
            warnings.warn("a user warning", UserWarning)
            warnings.warn("a deprecation in __main__", DeprecationWarning)
            warnings.warn("a pending deprecation", PendingDeprecationWarning)
        return 0
    if what == "where":
        print(os.getcwd(), os.environ.get("W2R_PROBE"), "W2R_ABSENT" in os.environ, os.path.basename(sys.argv[0]))
        return 0
    if what == "stdin":
        sys.stdout.write(sys.stdin.read().upper())
        return 0
    if what == "crash":
        print("half the output")
        print("and a message", file=sys.stderr)
        raise ValueError("a bug in the tool")
    raise AssertionError(what)


if __name__ == "__main__":
    sys.exit(probe(sys.argv[1:]))
