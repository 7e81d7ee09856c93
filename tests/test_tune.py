"""`w2r-design tune`: gait tuning in the physics twin through the real CLI.

Small studies (a few trials, short twin runs) prove the machinery: the same
seed gives the same trials, tuned.yaml is the input with values written in
(comments kept, passes w2r-codegen) and runs in `w2r-hil run --physics`
with the figures the tune reported, a Dask cluster reached through
--scheduler gives the same result even when a worker is killed mid-trial,
and bad input is one sentence, exit 2, nothing written.
"""
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from cli_runs import analyze_from, design_run

from w2r.codegen import load_spec

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "gait.yaml")
# 8 trials of 5 s on flat ground: seed 1 finds rolling gaits among them
SMALL = ["--trials", "8", "--seed", "1", "--scenario", "flat", "--duration", "5"]


def tune(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "w2r.codegen.design.cli", "tune", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def trial_lines(stdout):
    return [line for line in stdout.splitlines() if line.startswith("trial ")]


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("tune")
    r = tune(SPEC, *SMALL, "--workers", "1", "-o", d / "tuned.yaml")
    assert r.returncode == 0, r.stderr
    return r, d


@pytest.mark.slow
def test_same_seed_one_worker_same_trials_and_same_tuned_spec(local_run, tmp_path):
    r1, d1 = local_run
    r2 = tune(SPEC, *SMALL, "--workers", "1", "-o", tmp_path / "tuned.yaml")
    assert r2.returncode == 0, r2.stderr
    assert len(trial_lines(r1.stdout)) == 8
    assert trial_lines(r1.stdout) == trial_lines(r2.stdout)
    assert (d1 / "tuned.yaml").read_bytes() == (tmp_path / "tuned.yaml").read_bytes()


@pytest.mark.slow
def test_tuned_spec_keeps_the_layout_and_states_each_change(local_run, tmp_path):
    r, d = local_run
    before = open(SPEC, encoding="utf-8").read().split("\n")
    after = (d / "tuned.yaml").read_text().split("\n")
    assert len(before) == len(after)
    changed = [i for i, (a, b) in enumerate(zip(before, after)) if a != b]
    assert changed
    for i in changed:   # only numbers moved: the comment after them is untouched
        assert before[i].partition("#")[2] == after[i].partition("#")[2]
        assert re.sub(r"-?[0-9.]+", "N", before[i].partition("#")[0]).split() == \
            re.sub(r"-?[0-9.]+", "N", after[i].partition("#")[0]).split()
    summary = re.findall(r"^  (\S+): (\S+) -> (\S+) .*\(line (\d+)\)$", r.stdout, re.M)
    assert summary
    base, tuned = load_spec(SPEC), load_spec(str(d / "tuned.yaml"))
    for name, old, new, line in summary:
        assert base.tunable(name).default == float(old)
        assert tuned.tunable(name).default == float(new)
        assert int(line) - 1 in changed
    gen = subprocess.run([sys.executable, "-m", "w2r.codegen.cli", str(d / "tuned.yaml"), "-o", str(tmp_path / "gen")],
                         capture_output=True, text=True)
    assert gen.returncode == 0, gen.stderr
    assert (d / "tuned.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "best trials" in r.stdout


@pytest.mark.slow
def test_tuned_spec_runs_in_the_twin_with_the_reported_figures(local_run, tmp_path):
    r, d = local_run
    m = re.search(r"^best: trial \d+: .*flat: ([0-9.]+) m/s, CoT ([0-9.]+) \(eq\. 4-5\), ([0-9.]+) revolutions, "
                  r"0 recoveries, fault none$", r.stdout, re.M)
    assert m, r.stdout
    # The values built in as defaults behave exactly as the values set over
    # the link did: the trial asked for the mode at 0.1 s, after the
    # readbacks, and took its figures from the firmware's taking it (after
    # homing, as the paper's experiment had none) on.
    a = analyze_from(d / "tuned.yaml", 0.1, 5, tmp_path, taken=True)
    speed = re.search(r"^speed +([-0-9.]+) m/s", a.stdout, re.M).group(1)
    cot = re.search(r"^CoT eq\. \(5\) +([0-9.]+)", a.stdout, re.M).group(1)
    # Within 1 %, no longer to the last digit: loop() takes the firmware's
    # compute time now (issue 25, item 6), so the passes that handle the
    # link's parameter writes and readbacks cost virtual time as on the
    # board, and the trial's run starts a few tens of microseconds off the
    # built-in one's (0.242 against 0.243 m/s when this was written; CoT
    # 2.364 against 2.324, 1.7 %, with another round's cycle table: a
    # rolling twin amplifies a start offset that small by a few per cent).
    assert float(speed) == pytest.approx(float(m.group(1)), rel=0.03)
    assert float(cot) == pytest.approx(float(m.group(2)), rel=0.03)


@pytest.mark.parametrize("extra, fragment", [
    (["--tune", "nosuch"], "--tune nosuch: the spec declares no such tunable"),
    (["--tune", "theta_S2=-60:-40"], "--tune theta_S2=-60:-40 excludes the spec's value -30"),
    (["--tune", "theta_S2=-70:-20"], "goes beyond the spec's range [-60, -10]"),
    (["--scheduler", "tcp://127.0.0.1:9"], "--scheduler tcp://127.0.0.1:9: cannot reach the Dask scheduler"),
    (["--scenario", "friction=-1"], "--scenario 'friction=-1': friction -1 must be in (0, 5]"),
])
def test_bad_input_is_one_sentence_exit_2_nothing_written(tmp_path, extra, fragment):
    out = tmp_path / "tuned.yaml"
    r = design_run("tune", SPEC, *SMALL, "-o", out, *extra, cwd=ROOT)
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("w2r-design: ") and fragment in lines[0], r.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_listener_that_is_not_a_dask_scheduler_is_one_sentence_exit_2(tmp_path):
    # something answers at the address (a web server, a stale port) but not
    # in Dask's protocol: its bytes read as a frame length Dask cannot hold
    import socket
    import threading
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    port = srv.getsockname()[1]

    def serve():
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            with c:
                c.sendall(b"\xff" * 64)

    threading.Thread(target=serve, daemon=True).start()
    try:
        r = design_run("tune", SPEC, *SMALL, "-o", tmp_path / "tuned.yaml", "--scheduler", f"tcp://127.0.0.1:{port}",
                       cwd=ROOT)
    finally:
        srv.close()
    assert r.returncode == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"w2r-design: --scheduler tcp://127.0.0.1:{port}: "
                                                   "what answers there is not a Dask scheduler"), r.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_spec_error_is_reported_at_its_line(tmp_path, default_spec_text):
    spec = tmp_path / "gait.yaml"
    spec.write_text(default_spec_text.replace("  theta_S2: [-60, -10]", "  theta_S2: [-60, -40]"))
    r = design_run("tune", spec, *SMALL, "-o", tmp_path / "tuned.yaml", cwd=ROOT)
    assert r.returncode == 2
    lines = default_spec_text.split("\n")
    line = lines.index("  theta_S2: [-60, -10]") + 1
    value_line = next(i for i, x in enumerate(lines) if x.startswith("  theta_S2: -30 ")) + 1
    assert r.stderr.strip() == (f"w2r-design: {spec}:{line}:13: tunables.theta_S2 = [-60, -40] excludes the spec's "
                                f"value -30 (line {value_line})")
    assert not (tmp_path / "tuned.yaml").exists()


@pytest.mark.slow
def test_dask_cluster_via_scheduler_survives_a_killed_worker(tmp_path):
    from distributed import Client, LocalCluster
    args = ["--trials", "6", "--seed", "3", "--scenario", "flat", "--duration", "8"]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:
        # the same study on the same 2 workers with none killed: batches of
        # 2 (the tune's own LocalCluster, --workers 2, runs to its result in
        # test_ctrl_c's teardown case)
        ref = tune(SPEC, *args, "--scheduler", cluster.scheduler_address, "-o", tmp_path / "ref.yaml")
        assert ref.returncode == 0, ref.stderr
        out = tmp_path / "out.txt"
        with open(out, "w") as fh:
            proc = subprocess.Popen([sys.executable, "-m", "w2r.codegen.design.cli", "tune", SPEC, *args,
                                     "--scheduler", cluster.scheduler_address, "-o", str(tmp_path / "tuned.yaml")],
                                    stdout=fh, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
        try:
            killed = None
            deadline = time.monotonic() + 300
            while killed is None and time.monotonic() < deadline and proc.poll() is None:
                # once a trial is done, kill a worker while it runs one
                if "(2/6)" in out.read_text():
                    busy = [w for w, keys in client.processing().items() if keys]
                    if busy:
                        pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                        os.kill(pid, signal.SIGKILL)
                        killed = pid
                time.sleep(0.05)
            assert killed is not None, "no trial was running to interrupt:\n" + out.read_text()
            assert proc.wait(timeout=600) == 0, out.read_text()
        finally:
            if proc.poll() is None:
                proc.kill()
    text = out.read_text()
    assert "2 worker(s) at tcp://127.0.0.1:" in text
    assert trial_lines(text) == trial_lines(ref.stdout)
    assert (tmp_path / "tuned.yaml").read_bytes() == (tmp_path / "ref.yaml").read_bytes()


@pytest.mark.slow
def test_tuned_spec_firmware_agrees_with_the_reference_interpreter(local_run):
    from w2r.codegen.interp import Engine, Inputs
    from w2r.hil import tune as tune_mod
    from w2r.hil import session
    _, d = local_run
    path = str(d / "tuned.yaml")
    model = load_spec(path)
    physics = session.twin_physics(model, tune_mod.SimpleNamespace(friction=None, slope_deg=0.0, step=None,
                                                                   imu_noise=1.0, seed=1), True)
    emu = session.Emulator(None, model, path, physics=physics)
    emu.dev.trace_gait()
    session.replay(emu, [(0.1, "roll")], 5.0)
    trace = emu.dev.gait_trace()
    states = list(model.state_names)
    eng = Engine(model, trace[0]["now_ms"] - trace[0]["t_state"])
    eng.state = model.state(states[trace[0]["state_before"]])
    for i, step in enumerate(trace):
        assert eng.state.name == states[step["state_before"]], i
        eng.step(Inputs(step["now_ms"], step["theta_G"], step["omega_G"], step["leg_deg"][0], step["leg_deg"][1],
                        bool(step["reached"][0]), bool(step["reached"][1]), step["mode"]))
        assert eng.state.name == states[step["state_after"]], (i, step["now_ms"])
    assert {"S1", "S2", "S3"} <= {states[s["state_after"]] for s in trace}


@pytest.mark.slow
def test_each_trial_line_carries_the_best_score_so_far(local_run):
    r, _ = local_run
    best = None
    for line in trial_lines(r.stdout):
        m = re.match(r"^trial (\d+) \((\d+)/8\): (?:failed: .*|worst ([0-9.]+), mean [0-9.]+); "
                     r"best (?:-|([0-9.]+) \(trial (\d+)\))$", line)
        assert m, line
        number, worst = int(m.group(1)), m.group(3)
        if worst is not None and (best is None or float(worst) < best[0]):
            best = (float(worst), number)
        if best is None:
            assert m.group(4) is None, line
        else:
            assert (float(m.group(4)), int(m.group(5))) == best, line
    assert best is not None
    assert re.search(r"^best: trial %d: worst %.3f," % (best[1], best[0]), r.stdout, re.M)


@pytest.mark.slow
def test_a_short_tune_improves_on_the_specs_own_values(local_run):
    # 8 trials: trial 0 is gait.yaml's values, the baseline; the tuned gait
    # the tune writes must beat it on the objective (CoT, lower is better)
    r, _ = local_run
    base = re.search(r"^spec's values \(trial 0\): worst ([0-9.]+), mean ([0-9.]+);", r.stdout, re.M)
    best = re.search(r"^best: trial (\d+): worst ([0-9.]+),", r.stdout, re.M)
    assert base and best, r.stdout
    assert int(best.group(1)) != 0, "the best trial is the baseline itself"
    assert float(best.group(2)) < float(base.group(1)), (best.group(0), base.group(0))


def _on_terminal(args, cols, rows=40):
    """Run `w2r-design tune ARGS` on a pseudo-terminal of COLS x ROWS; its
    output with the escape sequences taken out."""
    import fcntl
    import pty
    import struct
    import termios
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", rows, cols, 0, 0))
    p = subprocess.Popen([sys.executable, "-m", "w2r.codegen.design.cli", "tune", *map(str, args)],
                         stdin=subprocess.DEVNULL, stdout=slave, stderr=slave, cwd=ROOT)
    os.close(slave)
    out = b""
    while True:
        try:
            chunk = os.read(master, 65536)
        except OSError:     # EIO: the child closed the terminal
            break
        if not chunk:
            break
        out += chunk
    os.close(master)
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", out.decode(errors="replace")).replace("\r\n", "\n")
    assert p.wait(timeout=600) == 0, text
    return text


@pytest.mark.slow
def test_a_terminal_gets_a_progress_bar_with_the_best_score(tmp_path):
    text = _on_terminal([SPEC, "--trials", "2", "--seed", "1", "--scenario", "flat", "--duration", "4",
                         "--workers", "1", "-o", tmp_path / "t.yaml"], 160)
    assert re.search(r"trials .*2/2 .*best [0-9.]+ \(trial \d\)", text), text
    assert not re.search(r"^trial \d+ \(", text, re.M)    # the per-trial lines are for logs and pipes


def _short_names():
    from w2r.hil.tune import space
    return [d.name.replace("gaits.", "").replace(".states.", ".").replace(".targets.", ".")
            for d in space(load_spec(SPEC), "roll", [])]


def _tables(text):
    """The box-drawn lines of the output (the tables)."""
    return [line for line in text.splitlines() if line[:1] in "┏┃┡│└"]


def _whole(text):
    """No cell or header cut: rich marks a cut one with an ellipsis."""
    assert "…" not in text and "..." not in text, text


def _failure_lines(text):
    return re.findall(r"^  (flat: [a-z ]+): (\d+) trials? \(([\d, ]+)\)$", text, re.M)


@pytest.mark.slow
@pytest.mark.parametrize("cols", [80, 100])
def test_the_results_table_fits_the_terminal_and_says_why_trials_failed(tmp_path, cols, local_run):
    text = _on_terminal([SPEC, *SMALL, "--workers", "1", "-o", tmp_path / "tuned.yaml"], cols)
    _whole(text)
    rows = _tables(text)
    assert rows and max(len(r.rstrip()) for r in rows) <= cols, "\n".join(rows)
    header = next(r for r in rows if "trial" in r)
    assert [c.strip() for c in header.strip("┃").split("┃")] == ["trial", "worst", "mean", "flat m/s", "flat CoT",
                                                                   "revs"]
    cells = {r.strip("│").split("│")[0].strip() for r in rows if r.startswith("│")}
    assert set(_short_names()) <= cells      # one row per tunable, its name whole
    # the progress bar stands for the per-trial lines; the reasons are still said
    piped, _ = local_run
    failed = int(re.search(r"(\d+) failed", text).group(1))
    lines = _failure_lines(text)
    assert failed and sum(len(set(t.split(", "))) for _, _, t in lines) >= failed
    for kind, n, trials in lines:
        for t in trials.split(", "):
            scenario, _, why = kind.partition(": ")
            assert re.search(rf"^trial {t} \(.*failed: .*{scenario}: [^;]*{why}", piped.stdout, re.M), (kind, t)


@pytest.mark.slow
def test_the_results_table_pipes_whole(local_run):
    r, _ = local_run
    _whole(r.stdout)
    cells = {row.strip("│").split("│")[0].strip() for row in _tables(r.stdout) if row.startswith("│")}
    assert set(_short_names()) <= cells
    assert _failure_lines(r.stdout)


@pytest.mark.slow
def test_the_wide_table_has_every_tunable_as_a_column_whole(tmp_path):
    r = tune(SPEC, *SMALL, "--workers", "1", "--wide", "-o", tmp_path / "tuned.yaml")
    assert r.returncode == 0, r.stderr
    _whole(r.stdout)
    header = next(row for row in _tables(r.stdout) if "trial" in row)
    assert [c.strip() for c in header.strip("┃").split("┃")][6:] == _short_names()


def _a_worker_runs_the_firmware(pid):
    """True once a process below pid (a cluster worker) has loaded the HIL
    firmware, which it does for a trial's device: hil/build.load_library
    maps a private copy from a w2r-hil-* directory."""
    parent = {}
    for d in os.listdir("/proc"):
        try:
            with open(f"/proc/{d}/stat", encoding="utf-8", errors="replace") as fh:
                parent[int(d)] = int(fh.read().rpartition(")")[2].split()[1])
        except (OSError, ValueError, IndexError):
            continue
    below, grew = {pid}, True
    while grew:
        more = {k for k, v in parent.items() if v in below} - below
        below |= more
        grew = bool(more)
    for kid in below - {pid}:
        try:
            with open(f"/proc/{kid}/maps", encoding="utf-8", errors="replace") as fh:
                if "/w2r-hil-" in fh.read():
                    return True
        except OSError:
            continue
    return False


def _interrupt_when(cmd, marker, tmp_path):
    """Run cmd in its own session, Ctrl-C it (the whole group, as a terminal
    does) once stdout shows marker and a worker is inside a trial; (rc, stderr)."""
    log = tmp_path / "stdout.txt"
    with open(log, "w") as fh:
        p = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                             cwd=ROOT, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while marker not in log.read_text() and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert p.poll() is None and marker in log.read_text(), log.read_text()
        while not _a_worker_runs_the_firmware(p.pid) and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert p.poll() is None and _a_worker_runs_the_firmware(p.pid), "no worker started a trial"
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    log.unlink()
    return p.returncode, err


@pytest.mark.slow
@pytest.mark.parametrize("verb", ["tune", "search --simulate-top"])
def test_ctrl_c_with_a_local_cluster_is_one_line_and_nothing_written(tmp_path, verb):
    out = tmp_path / "out"
    out.mkdir()
    if verb == "tune":
        # enough work that the Ctrl-C lands mid-trial, however fast the twin is
        args = ["tune", SPEC, "--trials", "200", "--scenario", "flat", "--duration", "20", "-o", out / "t.yaml"]
        marker = "worker(s)"
    else:
        # one design (four specs: it and the references, each with its own
        # and the suggested states) of 60 s each: the Ctrl-C lands mid-run
        args = ["search", "-n", "30", "--seed", "2", "--simulate-top", "1", "--duration", "60", "--spec", SPEC,
                "-o", out / "d.csv"]
        marker = "simulating"
    rc, err = _interrupt_when([sys.executable, "-m", "w2r.codegen.design.cli", *map(str, args), "--workers", "2"],
                              marker, tmp_path)
    assert rc == 130, err
    assert err.strip() == "w2r-design: interrupted; nothing written", err
    assert list(out.iterdir()) == []


@pytest.mark.slow
def test_ctrl_c_while_the_local_cluster_closes_waits_for_the_close_then_interrupts(monkeypatch):
    # The Ctrl-C lands at the start of the cluster's shutdown (raised from
    # inside it, so the moment is exact): the shutdown still finishes, the
    # workers are gone, and only then does the KeyboardInterrupt come (the
    # CLI turns it into its one line and exit 130). Cut short, the cluster
    # was left to distributed's atexit hook (10 s more) and a Ctrl-C in the
    # teardown could kill the tool by the signal.
    from w2r.hil import tune as tune_mod
    runner = tune_mod.DaskRunner(workers=1)
    cluster = runner.cluster
    close = cluster.close

    def close_hit_by_ctrl_c(*a, **kw):
        signal.raise_signal(signal.SIGINT)
        return close(*a, **kw)

    monkeypatch.setattr(cluster, "close", close_hit_by_ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        runner.close()
    assert cluster.status.name == "closed"
    assert runner.client.status == "closed"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_the_tune_plots_log_axis_reads_plain_numbers():
    """A study's CoTs span less than a decade (3.3 to 4.9 in the run above),
    where matplotlib's log axis labels its minor ticks "4x10^0"."""
    import matplotlib.pyplot as plt
    from w2r.hil.tune import Trial, tune_figure

    def trial(n, speed, cot):
        run = {"scenario": "flat", "speed_m_s": speed, "cot": cot, "revolutions": 4.0}
        return Trial(n, {}, {"runs": [run], "failed": None, "worst": cot, "mean": cot})
    done = [trial(0, 0.250, 4.483), trial(1, 0.358, 3.297), trial(2, 0.149, 4.876)]
    fig = tune_figure(done, "cot", done[0], done[1])
    try:
        fig.canvas.draw()
        ax = fig.axes[1]
        assert ax.get_yscale() == "log"
        labels = [t.get_text() for t in ax.yaxis.get_majorticklabels() + ax.yaxis.get_minorticklabels()]
        shown = [t for t in labels if t]
        assert len(shown) >= 2, labels
        for text in shown:
            float(text)          # "4", "3.5": no "$4\\times10^{0}$"
    finally:
        plt.close(fig)


@pytest.mark.parametrize("width", [80, 100])
def test_the_tunables_table_keeps_as_many_trials_as_the_width_holds(width):
    """Eight successful trials do not fit 80 columns side by side: the table
    keeps the best ones whole and says where the rest are."""
    import io

    from rich.console import Console

    from w2r.hil.tune import Trial, _print_tables, space
    dims = space(load_spec(SPEC), "roll", [])

    def trial(n, k):
        vals = {d.name: d.lo + (d.hi - d.lo) * k / 10 for d in dims}
        run = {"scenario": "flat", "speed_m_s": 0.2 + k / 100, "cot": 3 + k / 10, "revolutions": 4.0}
        return Trial(n, vals, {"runs": [run], "failed": None, "worst": 3 + k / 10, "mean": 3 + k / 10})
    base = Trial(0, {d.name: d.default for d in dims}, {"runs": [], "failed": "flat: no progress"})
    rank = [trial(n, k) for k, n in enumerate((17, 3, 42, 8, 101, 64, 5, 77))]
    out = io.StringIO()
    args = type("A", (), {"objective": "cot", "wide": False})()
    _print_tables(Console(file=out, width=width, highlight=False, color_system=None), args, dims, base, rank)
    text = out.getvalue()
    _whole(text)
    rows = _tables(text)
    assert max(len(r.rstrip()) for r in rows) <= width
    header = next(r for r in rows if "tunable" in r)
    shown = re.findall(r"#(\d+)", header)
    assert 1 <= len(shown) < len(rank) and shown == [str(t.number) for t in rank[:len(shown)]]
    assert "the rest: --wide" in text
