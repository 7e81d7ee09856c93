"""Issue 27, a 1 M-row log: the loader parses a megabyte of plain rows at
a time in C (numpy's loadtxt) and every other block through csv.reader,
cell by cell; a plot keeps only the rows its pixels show as the log
streams in. These hold the fast path to the slow one: the same log either
way, and each defect deep in a long log (past the first blocks, where the
fast path reads) found and named by its line as before, through the real
command line."""
import json
import os

import pytest

from cli_runs import hil_run
from test_host_helpers import ROOT, SPEC, run as host

REC = os.path.join(ROOT, "hil", "recordings", "upright.csv")
ROWS = 30_000          # about 5 MB: several of the loader's 1 MiB blocks
AT = 20_000            # a row in a block the fast path takes


@pytest.fixture(scope="module")
def long_rows(tmp_path_factory):
    """(header, rows, lines) of a replay's log repeated to ROWS rows, t_s and
    seq going on: rows as lists of cells, lines the same rows as text. Made
    once for the module and shared: the tests read them, never change them
    (a test that needs other rows copies the ones it changes)."""
    path = tmp_path_factory.mktemp("log") / "run.csv"
    assert hil_run("--imu", REC, "--csv", path, "--quiet").returncode == 0
    header, *rows = [x for x in path.read_text().splitlines() if not x.startswith("#")]
    out = []
    for k in range(ROWS):
        c = rows[k % len(rows)].split(",")
        c[0], c[1] = "%.3f" % (0.01 * k), str(k % 65536)
        out.append(tuple(c))
    return header, tuple(out), tuple(",".join(c) for c in out)


@pytest.fixture(scope="module")
def plain_log(tmp_path_factory, long_rows):
    """The long log as a file and as the loader reads it (logfile.load),
    read once for the module's tests to compare with (read-only)."""
    from w2r.host import logfile
    header, _, lines = long_rows
    path = _write_lines(tmp_path_factory.mktemp("plain") / "plain.csv", header, lines)
    return path, logfile.load(str(path))


def _write(path, header, rows, eol="\n"):
    return _write_lines(path, header, [",".join(c) for c in rows], eol)


def _write_lines(path, header, lines, eol="\n"):
    path.write_text(eol.join([header, *lines]) + eol, newline="")
    return path


def _changed(lines, at, row):
    """lines with the one at index at replaced by the cells of row."""
    return [*lines[:at], ",".join(row), *lines[at + 1:]]


def _col(header, name):
    return header.split(",").index(name)


def _same(a, b):
    assert a.header == b.header and list(a.lines) == list(b.lines) and a.rows_read == b.rows_read
    assert a.cols.keys() == b.cols.keys()
    for name in a.cols:
        assert list(a.cols[name]) == list(b.cols[name]), name


@pytest.mark.slow
def test_the_fast_path_reads_the_log_csv_reader_reads(tmp_path, long_rows):
    from w2r.host import logfile
    header, rows, _ = long_rows
    plain = _write(tmp_path / "plain.csv", header, rows)
    # one quoted cell (the same value) sends every block through csv.reader
    quoted = [list(c) for c in rows]
    quoted[0][_col(header, "state")] = '"%s"' % quoted[0][_col(header, "state")]
    slow = _write(tmp_path / "quoted.csv", header, quoted)
    _same(logfile.load(str(plain)), logfile.load(str(slow)))
    a, b = (host("analyze", p, "--json", "--spec", SPEC) for p in (plain, slow))
    assert a.returncode == b.returncode == 0, a.stderr + b.stderr
    assert {**json.loads(a.stdout), "log": None} == {**json.loads(b.stdout), "log": None}


@pytest.mark.parametrize("eol", ["\r\n", "\n"])
def test_comments_blank_lines_and_line_ends_deep_in_a_log(tmp_path, long_rows, plain_log, eol):
    from w2r.host import logfile
    header, _, lines = long_rows
    _, want = plain_log
    odd = _write_lines(tmp_path / "odd.csv", header, [*lines[:AT], "# a comment, with commas", "", *lines[AT:]], eol)
    got = logfile.load(str(odd))
    assert [ln for ln in got.lines] == [ln if ln <= AT + 1 else ln + 2 for ln in want.lines]
    got.lines = want.lines     # got is this test's own; want is only read
    _same(got, want)


@pytest.mark.parametrize("column, cell, said", [
    ("rear_duty", "x1", "column rear_duty: 'x1' is not a number"),
    ("rear_duty", "1_0", "column rear_duty: '1_0' is not a number"),
    ("front_duty", "inf", "column front_duty: 'inf' is not a finite number"),
    ("body_deg", "nan", "column body_deg: 'nan' is not a finite number"),
    ("t_s", "", "column t_s: '' is not a number"),
    ("rear_deg", "1,2", "expected {n} fields as in the header (line 1), got {more}"),
    ("rear_deg", None, "expected {n} fields as in the header (line 1), got {fewer}"),
])
@pytest.mark.parametrize("verb", ["analyze", "plot"])
def test_a_defect_deep_in_a_long_log_is_named_by_its_line(tmp_path, long_rows, column, cell, said, verb):
    header, rows, lines = long_rows
    n = len(header.split(","))
    said = said.format(n=n, more=n + 1, fewer=n - 1)
    row = list(rows[AT])
    if cell is None:
        del row[_col(header, column)]
    else:
        row[_col(header, column)] = cell
    log = _write_lines(tmp_path / "bad.csv", header, _changed(lines, AT, row))
    extra = ["-o", tmp_path / "p.png"] if verb == "plot" else []
    r = host(verb, log, "--spec", SPEC, *extra)
    assert r.returncode == 2 and r.stderr == f"w2r-host {verb}: {log}:{AT + 2}: {said}\n", r.stderr
    assert sorted(os.listdir(tmp_path)) == ["bad.csv"]


def test_a_cut_last_line_of_a_long_log_is_left_out(tmp_path, long_rows):
    header, _, lines = long_rows
    log = tmp_path / "cut.csv"
    log.write_text("\n".join([header, *lines])[:-7])
    r = host("plot", log, "-o", tmp_path / "p.png", "--spec", SPEC)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"plot: {ROWS - 1} rows to {tmp_path / 'p.png'}; its last line (line {ROWS + 1}) "
                               f"is incomplete"), r.stdout


@pytest.mark.slow
def test_a_plot_cut_down_as_the_log_streams_draws_what_the_whole_log_draws(tmp_path, long_rows, monkeypatch):
    # a plot keeps only the rows drawing needs while the log is read (a
    # 1 M-row plot held every row: 164 MiB): cut down every 4,096 rows or
    # once at the end, the rows it draws are the same
    from w2r.host import logfile, plot
    header, rows, _ = long_rows
    rows = [list(c) for c in rows]
    fault = _col(header, "fault")
    for k in range(len(rows)):
        if k >= 25_000:     # a device restart at row 25,000
            rows[k][0] = "%.3f" % (0.01 * (k - 25_000))
        rows[k][fault] = "stall_front" if 12_000 <= k < 12_003 else "none"
    path = _write(tmp_path / "long.csv", header, rows)
    whole = logfile.load(str(path), columns=plot.COLUMNS)
    monkeypatch.setattr(logfile, "REDUCE_ROWS", 4096)
    streamed = logfile.load(str(path), columns=plot.COLUMNS, reduce=plot.rows_to_draw)
    assert streamed.rows_read == len(whole) == ROWS and len(streamed) < ROWS / 2
    a, b = plot.for_drawing(whole), plot.for_drawing(streamed)
    assert len(a) < ROWS / 2
    _same_rows = (list(a.lines), {k: list(v) for k, v in a.cols.items()})
    assert (list(b.lines), {k: list(v) for k, v in b.cols.items()}) == _same_rows
    drawn = plot.plot(b, str(tmp_path / "p.png"))
    assert len(drawn["restarts"]) == 1 and [name for _, name in drawn["faults"]] == ["stall_front"]
