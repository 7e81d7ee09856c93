"""Issue 27, "Tracebacks and wrong sentences", the host and HIL cases,
through the real command lines: strict JSON, a BOM'd log, a cut last line
replayed, ASCII numbers only, a huge field, a device as a log, and the
decode header cases (names that would break or inject into the CSV, a
`created` far off, an UP record after the identify)."""
import json
import os

import pytest

from cli_runs import hil_run
from test_host_helpers import ROOT, SPEC, run as host
from test_host_rawlog import N_FRAMES, T0, _frames, write_capture
from w2r.host import rawlog

REC = os.path.join(ROOT, "hil", "recordings", "upright.csv")


@pytest.fixture(scope="module")
def recorded_log(tmp_path_factory):
    """A telemetry log as `w2r-hil run` writes it (a monitor log's columns,
    after the '# key: value' lines of its record)."""
    path = tmp_path_factory.mktemp("log") / "run.csv"
    assert hil_run("--imu", REC, "--csv", path, "--quiet").returncode == 0
    return path.read_text()


@pytest.fixture(scope="module")
def monitor_log(recorded_log):
    """The same without its record: the header is line 1 (a hand-made or an
    older log), so the cases below name rows by line."""
    return "".join(x for x in recorded_log.splitlines(keepends=True) if not x.startswith("#"))


def _strict(text):
    def no(c):
        raise ValueError(f"{c} is not JSON")
    return json.loads(text, parse_constant=no)


def test_analyze_json_is_strict_json_when_a_figure_overflows(tmp_path, monitor_log):
    lines = monitor_log.splitlines()
    k = lines[0].split(",").index("front_duty")
    rows = [lines[0]] + [",".join(c[:k] + ["1e308"] + c[k + 1:]) for c in (x.split(",") for x in lines[1:])]
    (tmp_path / "big.csv").write_text("\n".join(rows) + "\n")
    r = host("analyze", tmp_path / "big.csv", "--json", "--distance-m", "1", "--spec", SPEC)
    assert r.returncode == 0, r.stderr
    data = _strict(r.stdout)            # NaN / Infinity were printed before
    assert data["cost_of_transport"] is None and data["energy_total_j"] is None


@pytest.mark.parametrize("record", [False, True])
def test_a_log_with_a_bom_is_read(tmp_path, monitor_log, recorded_log, record):
    text = recorded_log if record else monitor_log
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + text.encode())
    (tmp_path / "plain.csv").write_text(text)
    a = host("analyze", tmp_path / "bom.csv", "--json", "--spec", SPEC)
    b = host("analyze", tmp_path / "plain.csv", "--json", "--spec", SPEC)
    assert a.returncode == 0, a.stderr
    got = _strict(a.stdout)
    assert {**got, "log": None} == {**_strict(b.stdout), "log": None}
    # the record is read through the BOM too (its first key is on line 1)
    assert ("log_record" in got) == record and (not record or got["log_record"]["format"] == "walk2roll-log 1")


def test_a_cut_last_line_is_left_out_by_the_replay_as_by_analyze(tmp_path, monitor_log):
    cut = monitor_log[:monitor_log.rstrip("\n").rfind(",", 0, len(monitor_log) - 40)]
    log = tmp_path / "cut.csv"
    log.write_text(cut)
    last = cut.count("\n") + 1
    a = host("analyze", log, "--spec", SPEC)
    assert a.returncode == 0, a.stderr
    r = hil_run("--imu", log, "--csv", tmp_path / "out.csv", "--quiet")
    assert r.returncode == 0, r.stderr
    assert (f"w2r-hil: {log}: its last line (line {last}) is incomplete, as a log cut off mid-write leaves it, "
            f"and was left out") in r.stderr
    # a short line that is not the last one is still an error
    lines = cut.splitlines()
    lines.insert(5, lines[5][:20])
    log.write_text("\n".join(lines) + "\n")
    r = hil_run("--imu", log, "--csv", tmp_path / "out2.csv", "--quiet")
    assert r.returncode == 2 and f"{log}:6: " in r.stderr and "fields where the header has" in r.stderr
    assert not (tmp_path / "out2.csv").exists()


NOT_ASCII = ["\u0661", "\uff11", "1_0", "\u0661.5"]


@pytest.mark.parametrize("value", NOT_ASCII + ["-inf", "nan"])
def test_set_takes_ascii_finite_numbers_only(value):
    # the value is refused before any port is opened: through w2r-host's
    # entry point in this process (inproc.run_main, the process's status
    # and output), one case as the process `set` is everywhere else
    if value == "nan":
        r = host("set", "/nonexistent-port", "pid.front.kp", value)
    else:
        from inproc import run_main
        from w2r.host.cli import main
        r = run_main(main, ["set", "/nonexistent-port", "pid.front.kp", value], cwd=ROOT, prog="w2r-host")
    assert r.returncode == 2
    said = "is not a finite number" if value in ("-inf", "nan") else "is not a number"
    assert r.stderr == f"w2r-host set: value {value!r} for pid.front.kp {said}\n"


@pytest.mark.parametrize("value", NOT_ASCII)
def test_hil_numbers_are_ascii(tmp_path, value):
    r = hil_run("--imu", REC, "--csv", tmp_path / "o.csv", "--set", f"pid.front.kp={value}")
    assert r.returncode == 2 and "is not a number" in r.stderr, r.stderr
    r = hil_run("--physics", "--csv", tmp_path / "o.csv", "--friction", value)
    assert r.returncode == 2 and "is not a number" in r.stderr, r.stderr


@pytest.mark.parametrize("value", NOT_ASCII)
def test_logs_and_recordings_take_ascii_numbers_only(tmp_path, monitor_log, value):
    lines = monitor_log.splitlines()
    cells = lines[3].split(",")
    for name in ("front_duty", "ax_g"):      # a column analyze reads, one the replay reads
        cells[lines[0].split(",").index(name)] = value
    lines[3] = ",".join(cells)
    log = tmp_path / "log.csv"
    log.write_text("\n".join(lines) + "\n")
    a = host("analyze", log, "--spec", SPEC)
    assert a.returncode == 2 and a.stderr.startswith(f"w2r-host analyze: {log}:4: column front_duty: ") \
        and "is not a number" in a.stderr, a.stderr
    r = hil_run("--imu", log, "--csv", tmp_path / "o.csv")
    assert r.returncode == 2 and f"{log}:4: ax_g value {value!r} is not a number" in r.stderr, r.stderr


def test_a_huge_field_is_one_sentence(tmp_path, monitor_log):
    lines = monitor_log.splitlines()
    lines[2] = lines[2].replace(",", ',"' + "x" * 200_000 + '",', 1)
    log = tmp_path / "huge.csv"
    log.write_text("\n".join(lines) + "\n")
    for verb in ("analyze", "plot"):
        extra = ["-o", tmp_path / "p.png"] if verb == "plot" else []
        r = host(verb, log, *extra)
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert r.stderr.startswith(f"w2r-host {verb}: {log}:3: not a telemetry log CSV (field larger than field "
                                   f"limit"), r.stderr
    assert sorted(os.listdir(tmp_path)) == ["huge.csv"]


def test_a_device_is_not_read_as_a_log():
    for verb in ("analyze", "plot"):
        r = host(verb, "/dev/zero", *(["-o", "/tmp/never-written.png"] if verb == "plot" else []))
        assert r.returncode == 2 and r.stderr == f"w2r-host {verb}: log /dev/zero is a character device, " \
                                                 f"not a CSV file\n", r.stderr
    assert not os.path.exists("/tmp/never-written.png")


# ---------------------------------------------------------------- decode
@pytest.mark.parametrize("names", [["A,B"], ["line\nbreak"], ["=cmd|' /C calc'!A0"], ["+1"], ["S1 "]])
@pytest.mark.parametrize("key", ["states", "modes", "faults"])
def test_decode_refuses_names_that_are_not_identifiers(tmp_path, key, names):
    from test_host_rawlog import LAYOUT
    import copy
    lay = copy.deepcopy(LAYOUT)
    lay[key] = lay[key][:1] + names + lay[key][1 + len(names):]
    raw = tmp_path / "c.raw"
    write_capture(raw, lay)
    r = host("decode", raw, "--csv", tmp_path / "out.csv")
    assert r.returncode == 2, r.stderr
    assert f"layout.{key}" in r.stderr and "which is not an identifier" in r.stderr
    assert len(r.stderr.splitlines()) == 1 and not (tmp_path / "out.csv").exists()


def _data_lines(path):
    """The CSV's header and rows (after the record's '#' lines)."""
    return [x for x in path.read_text().splitlines() if not x.startswith("#")]


@pytest.mark.parametrize("created", [T0 + 2 * 86400, T0 - 2 * 86400, 1e300, -1e300])
def test_decode_a_created_far_off_decodes_every_record(tmp_path, created):
    raw = tmp_path / "c.raw"
    write_capture(raw)
    blob = raw.read_bytes()
    n = int.from_bytes(blob[len(rawlog.MAGIC):len(rawlog.MAGIC) + 4], "little")
    meta = json.loads(blob[len(rawlog.MAGIC) + 4:len(rawlog.MAGIC) + 4 + n])
    meta["created"] = created
    head = json.dumps(meta, sort_keys=True).encode()
    raw.write_bytes(rawlog.MAGIC + len(head).to_bytes(4, "little") + head + blob[len(rawlog.MAGIC) + 4 + n:])
    r = host("decode", raw, "--csv", tmp_path / "out.csv")
    assert r.returncode == 0, r.stderr
    assert len(_data_lines(tmp_path / "out.csv")) == 1 + N_FRAMES


def test_decode_an_up_record_after_the_identify_is_said_and_fails(tmp_path):
    raw = tmp_path / "c.raw"
    meta = {"layout": __import__("test_host_rawlog").LAYOUT, "port": "/dev/ttyW2R", "baud": 115200,
            "spec": SPEC, "created": T0}
    w = rawlog.RawWriter(str(raw), meta)
    frames = _frames()
    w.record(rawlog.UP, T0, b"/dev/ttyW2R")
    keep = 100
    for i, f in enumerate(frames[:1 + keep]):          # identify, then 100 telemetry frames
        w.record(rawlog.RX, T0 + 0.01 * i, f)
    w.record(rawlog.UP, T0 + 2, b"/dev/ttyW2R")         # a reconnect, and no identify after it
    for i, f in enumerate(frames[1 + keep:]):
        w.record(rawlog.RX, T0 + 2 + 0.01 * i, f)
    w.close()
    r = host("decode", raw, "--csv", tmp_path / "out.csv")
    assert r.returncode == 1
    lost = N_FRAMES - keep
    assert f"; {lost} frames came on a link no identify frame verified" in r.stderr
    assert len(_data_lines(tmp_path / "out.csv")) == 1 + keep


@pytest.mark.slow
def test_plot_draws_a_long_log_decimated_with_the_same_extent_marks_and_limits(tmp_path, monitor_log,
                                                                               monkeypatch):
    from w2r.host import logfile, plot
    lines = monitor_log.splitlines()
    header, rows = lines[0], [r.split(",") for r in lines[1:]]
    i_fault = header.split(",").index("fault")
    out = [header]
    for k in range(6000):
        c = list(rows[k % len(rows)])
        t = (k if k < 4000 else k - 4000) * 0.01          # a device restart at row 4000
        c[0], c[1] = "%.3f" % t, str(k)
        c[i_fault] = "stall_front" if 2500 <= k < 2510 else "none"
        out.append(",".join(c))
    path = tmp_path / "long.csv"
    path.write_text("\n".join(out) + "\n")
    log = logfile.load(str(path), columns=plot.COLUMNS)
    full = plot.plot(log, str(tmp_path / "full.png"))
    monkeypatch.setattr(plot, "DRAW_ROWS", 2000)
    monkeypatch.setattr(plot, "DRAW_BUCKETS", 50)
    fewer = plot.plot(log, str(tmp_path / "fewer.png"))
    assert len(fewer["x"]) < len(full["x"]) / 4
    assert (fewer["x"][0], fewer["x"][-1]) == (full["x"][0], full["x"][-1])
    for key in ("restarts", "faults", "title", "xlabel", "axes"):
        assert fewer[key] == full[key], key


def test_a_fifo_without_a_writer_is_read_as_empty_not_waited_on(tmp_path, monitor_log):
    import subprocess

    from test_host_helpers import cli
    # analyze, plot and decode of a FIFO nobody writes hung for good
    fifo = tmp_path / "f"
    os.mkfifo(fifo)
    for verb, extra, said in (("analyze", [], f"{fifo}: the log is empty (no header line)"),
                              ("plot", ["-o", tmp_path / "p.png"], f"{fifo}: the log is empty (no header line)"),
                              ("decode", ["--csv", tmp_path / "o.csv"], f"{fifo} is not a w2r-host raw capture")):
        # a process with a time-out: before, each waited for a writer forever
        args = [verb, fifo, *extra] + (["--spec", SPEC] if verb == "analyze" else [])
        r = subprocess.run(cli(*args), capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert r.returncode == 2 and said in r.stderr, (verb, r.stderr)
    r = host("convert", fifo, tmp_path / "o.mcap")
    assert r.returncode == 2 and "is not a regular file: convert reads it twice" in r.stderr, r.stderr
    assert sorted(os.listdir(tmp_path)) == ["f"]


def test_a_pipe_is_read_as_the_csv_it_carries(tmp_path, recorded_log):
    # a pipe's first bytes are not taken to look for the MCAP magic
    import subprocess
    import sys
    (tmp_path / "log.csv").write_text(recorded_log)
    want = host("analyze", tmp_path / "log.csv", "--json", "--spec", SPEC)
    r = subprocess.run(["bash", "-c", f'"{sys.executable}" -m w2r.host.cli analyze <(cat "{tmp_path / "log.csv"}") '
                                      f'--json --spec "{SPEC}"'], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert {**_strict(r.stdout), "log": None} == {**_strict(want.stdout), "log": None}


@pytest.mark.parametrize("at", [5, 4095, 4096, 4097, 9000])
def test_a_bad_cell_in_a_long_log_names_its_line_wherever_the_blocks_fall(tmp_path, monitor_log, at):
    # the loader takes whole-row blocks of 4,096 records at once: the line
    # it names must be the cell's, at and around a block's edges, and after
    # a quoted line break (a record two lines long) as well
    header, *rows = monitor_log.splitlines()
    k = header.split(",").index("rear_deg")
    s = header.split(",").index("state")
    body = [rows[i % len(rows)] for i in range(10000)]
    cells = body[1].split(",")
    cells[s] = '"S1\nS1"'
    body[1] = ",".join(cells)
    cells = body[at].split(",")
    cells[k] = "x1"
    body[at] = ",".join(cells)
    log = tmp_path / "long.csv"
    log.write_text("\n".join([header] + body) + "\n")
    r = host("plot", log, "-o", tmp_path / "p.png", "--spec", SPEC)
    line = at + 3        # the header, the 1-based row, the quoted break
    assert r.returncode == 2 and f"{log}:{line}: column rear_deg: 'x1' is not a number" in r.stderr, r.stderr
    assert not (tmp_path / "p.png").exists()
