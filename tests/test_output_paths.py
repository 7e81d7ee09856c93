"""The output-path rule (codegen/outpath.py, README "Output files"; issue 27,
"Destroys what is not ours"), through every tool's real command line:

- an output that exists and is not a regular file (a device, FIFO, socket
  or folder) is refused in one sentence before any work, and left as it is;
- a symlink is followed: the link stays, its target gets the file;
- a missing folder is said before any work (``--film nodir/f.png`` before
  the simulation);
- files get the umask's mode (``run`` wrote 0600);
- SIGTERM stops a run as Ctrl-C does (one line, nothing left, exit 143);
  the temporary a SIGKILL leaves is removed by the next writer there.
"""
import os
import signal
import socket
import stat
import subprocess
import sys
import time

import pytest

from cli_runs import design_run, hil_run
from codegen_runs import codegen
from toolchains import skip_unless
from test_host_helpers import ROOT, SPEC, run as host

REC = os.path.join(ROOT, "hil", "recordings", "upright.csv")


def _fifo(path):
    os.mkfifo(path)


def _socket(path):
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(path))
    s.close()     # the node stays


def _folder(path):
    os.mkdir(path)


def _device(path):
    # A character device of our own (/dev/null's numbers) in tmp_path: before
    # the rule, a run as root renamed a CSV over the node given to it.
    skip_unless(os.geteuid() == 0, "making a device node needs root")
    os.mknod(path, 0o644 | stat.S_IFCHR, os.makedev(1, 3))


KINDS = {"fifo": (_fifo, "a FIFO"), "socket": (_socket, "a socket"), "folder": (_folder, "a folder"),
         "device": (_device, "a character device")}


@pytest.fixture(scope="module")
def replay_log(tmp_path_factory):
    """A real telemetry log, the plot's input (read-only)."""
    log = tmp_path_factory.mktemp("replay") / "in.csv"
    assert hil_run("--imu", REC, "--gait", SPEC, "--csv", log, "--quiet").returncode == 0
    return log


def _host_here(*args):
    # w2r-host's entry point in this process (inproc.run_main: the process's
    # status and output) for a verb test_host_helpers.run starts as a
    # process: monitor refuses its output before it opens any port
    from inproc import run_main
    from w2r.host.cli import main
    return run_main(main, args, cwd=ROOT, prog="w2r-host")


def _writers(tmp_path, target, log):
    """(tool, CompletedProcess) of every command that writes a file, each
    with ``target`` as its output; the inputs are real ones."""
    raw = tmp_path / "in.raw"
    raw.write_bytes(b"any bytes: the output is checked first")
    yield "w2r-hil run --csv", hil_run("--imu", REC, "--gait", SPEC, "--csv", target, "--quiet")
    yield "w2r-hil run --film", hil_run("--physics", "--gait", SPEC, "--csv", tmp_path / "twin.csv",
                                        "--film", target, "--duration", "0.5", "--quiet")
    yield "w2r-host decode --csv", host("decode", raw, "--csv", target)
    yield "w2r-host plot -o", host("plot", log, "-o", target)
    yield "w2r-host monitor --csv", _host_here("monitor", tmp_path / "no-port", "--csv", target)
    yield "w2r-codegen --diagram", codegen(SPEC, "-o", tmp_path / "gen", "--diagram", target, "-q")
    yield "w2r-design contour -o", design_run("contour", SPEC, "-o", target)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_an_output_that_is_not_a_regular_file_is_refused_and_left_alone(tmp_path, replay_log, kind):
    make, said = KINDS[kind]
    node = tmp_path / "out.png"
    make(node)
    before = os.lstat(node)
    for tool, r in _writers(tmp_path, node, replay_log):
        assert r.returncode == 2, (tool, r.returncode, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and str(node) in lines[0] and f"it is {said}" in lines[0], (tool, r.stderr)
        now = os.lstat(node)
        assert (stat.S_IFMT(now.st_mode), now.st_ino) == (stat.S_IFMT(before.st_mode), before.st_ino), tool
        assert not [n for n in os.listdir(tmp_path) if "w2r-part" in n], tool
    # "before any work": the twin run never started, so it wrote nothing
    assert not (tmp_path / "twin.csv").exists()
    assert not (tmp_path / "gen").exists()


def test_a_symlink_to_a_device_is_refused_naming_where_it_leads(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    link = tmp_path / "log.csv"
    link.symlink_to(fifo)
    r = hil_run("--imu", REC, "--gait", SPEC, "--csv", link, "--quiet")
    assert r.returncode == 2
    assert r.stderr == f"w2r-hil: --csv {link}: it is a FIFO (the link leads to {fifo}), not a regular file; " \
                       f"outputs are written only as regular files, so it is left as it is\n"
    assert link.is_symlink() and stat.S_ISFIFO(os.stat(link).st_mode)


def test_a_symlink_is_followed_and_stays_a_link(tmp_path):
    (tmp_path / "logs").mkdir()
    real = tmp_path / "logs" / "run.csv"
    link = tmp_path / "latest.csv"
    link.symlink_to(real)          # dangling until the first run
    for _ in range(2):             # creates the target, then replaces it
        r = hil_run("--imu", REC, "--gait", SPEC, "--csv", link, "--quiet")
        assert r.returncode == 0, r.stderr
        assert link.is_symlink() and os.readlink(link) == str(real)
        # the log's record ('# key: value' lines), then the header
        assert [x for x in real.read_text().splitlines() if not x.startswith("#")][0].startswith("t_s,")
    plot = tmp_path / "plot.png"
    plot.symlink_to(tmp_path / "logs" / "plot.png")
    assert host("plot", real, "-o", plot).returncode == 0
    assert plot.is_symlink() and (tmp_path / "logs" / "plot.png").read_bytes()[:4] == b"\x89PNG"
    assert sorted(os.listdir(tmp_path / "logs")) == ["plot.png", "run.csv"]


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_files_get_the_umasks_mode(tmp_path, umask):
    old = os.umask(umask)
    try:
        outs = {"run.csv": hil_run("--imu", REC, "--gait", SPEC, "--csv", tmp_path / "run.csv", "--quiet"),
                "plot.png": host("plot", tmp_path / "run.csv", "-o", tmp_path / "plot.png"),
                "g.mmd": codegen(SPEC, "-o", tmp_path / "gen", "--diagram", tmp_path / "g.mmd", "-q")}
    finally:
        os.umask(old)
    for name, r in outs.items():
        assert r.returncode == 0, (name, r.stderr)
        assert stat.S_IMODE(os.stat(tmp_path / name).st_mode) == 0o666 & ~umask, name


def test_a_missing_folder_is_said_before_the_simulation(tmp_path):
    r = hil_run("--physics", "--gait", SPEC, "--csv", tmp_path / "run.csv", "--film", tmp_path / "nodir" / "f.png")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == f"w2r-hil: --film {tmp_path / 'nodir' / 'f.png'}: the folder {tmp_path / 'nodir'} " \
                       f"does not exist\n"
    assert os.listdir(tmp_path) == []


def _long_run(tmp_path):
    """A looping replay of an hour, as a process (signals are the point)."""
    proc = subprocess.Popen([sys.executable, "-m", "w2r.hil.cli", "run", "--imu", REC, "--gait", SPEC,
                             "--loop", "--duration", "3600", "--csv", str(tmp_path / "long.csv"), "--quiet"],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not [n for n in os.listdir(tmp_path) if "w2r-part" in n]:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    return proc


def test_sigterm_is_ctrl_c_and_a_sigkilled_runs_temporary_is_removed_next_time(tmp_path):
    proc = _long_run(tmp_path)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and err == "w2r-hil: terminated (SIGTERM)\n" and out == ""
    assert os.listdir(tmp_path) == []

    proc = _long_run(tmp_path)
    proc.kill()
    proc.communicate(timeout=60)
    left = [n for n in os.listdir(tmp_path) if "w2r-part" in n]
    assert left == [f".long.w2r-part-{proc.pid}.csv"]
    # A temporary of a live writer (this process's parent, as another
    # folder's owner would have it) is never touched.
    live = tmp_path / f".other.w2r-part-{os.getppid()}.csv"
    live.write_text("being written")
    r = hil_run("--imu", REC, "--gait", SPEC, "--csv", tmp_path / "next.csv", "--quiet")
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == sorted(["next.csv", live.name])


def test_a_second_output_of_one_run_is_not_the_first(tmp_path):
    r = hil_run("--physics", "--gait", SPEC, "--csv", tmp_path / "a.png", "--film", tmp_path / "a.png")
    assert r.returncode == 2 and "give them two names" in r.stderr and os.listdir(tmp_path) == []


def test_serve_replaces_only_its_own_stale_link(tmp_path):
    from inproc import run_main
    from w2r.hil import cli as hil_cli
    link = tmp_path / "ttyW2R"
    link.symlink_to(tmp_path / "users-file")
    r = run_main(hil_cli.main, ["serve", "--imu", REC, "--gait", SPEC, "--link", link], prog="w2r-hil")
    assert r.returncode == 2
    assert r.stderr == (f"w2r-hil: --link {link} is a link to {tmp_path / 'users-file'}, not to a "
                        f"pseudo-terminal of an earlier serve: it is left as it is\n")
    assert os.readlink(link) == str(tmp_path / "users-file")
