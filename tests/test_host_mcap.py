"""Logs in the formats robotics tools open (issue 24): MCAP from the twin, the
monitor and convert, read back with the `mcap` library's own reader; the
log's record of its spec in CSV and MCAP; the monitor's live UDP stream;
a monitor SIGKILLed mid-run leaves an MCAP that reads back."""
import json
import os
import signal
import socket

import pytest
from mcap.reader import make_reader

from cli_runs import hil_run
from test_host_helpers import ROOT, SPEC, csv_rows, read_csv, run, start, summary, wait_for

from w2r.hil.pytest_plugin import hil_serve  # noqa: E402,F401  (fixture)

REC = os.path.join(ROOT, "hil", "recordings")
SPEED = 4


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    d = tmp_path_factory.mktemp("mcap")
    r = hil_run("--physics", "--gait", SPEC, "--mode", "roll@0.5", "--duration", "4", "--csv", d / "run.csv",
                "--mcap", d / "run.mcap", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return d, r


def summary_of(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        chans = {ch.topic: (s.schemas[ch.schema_id].name, s.schemas[ch.schema_id].encoding, ch.message_encoding,
                            s.statistics.channel_message_counts.get(cid, 0)) for cid, ch in s.channels.items()}
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        return chans, meta, s


def test_twin_run_as_mcap_has_every_channel_schema_and_the_spec(twin):
    d, r = twin
    header, rows = read_csv(d / "run.csv")
    chans, meta, s = summary_of(d / "run.mcap")
    assert chans["/telemetry"] == ("walk2roll.Telemetry", "jsonschema", "json", len(rows))
    assert chans["/twin/truth"] == ("walk2roll.TwinTruth", "jsonschema", "json", len(rows))
    moves = [line for line in r.stdout.splitlines() if "->" in line]
    assert chans["/events"][:3] == ("walk2roll.Transition", "jsonschema", "json") and chans["/events"][3] == len(moves)
    assert chans["/faults"][:3] == ("walk2roll.Fault", "jsonschema", "json")
    assert s.statistics.chunk_count > 3          # small chunks: a kill costs little
    from w2r.codegen import load_spec
    model = load_spec(SPEC)
    assert meta["walk2roll"]["spec_hash"] == f"0x{model.spec_hash:08x}"
    assert meta["walk2roll"]["robot"] == model.robot["name"] and meta["walk2roll"]["firmware"]
    assert meta["spec"]["text"] == open(SPEC, encoding="utf-8").read()
    # the schema describes the message: every property is in each one, with its type
    with open(d / "run.mcap", "rb") as f:
        for schema, _ch, msg in make_reader(f).iter_messages(topics=["/telemetry"]):
            props = json.loads(schema.data)["properties"]
            obj = json.loads(msg.data)
            assert list(obj) == list(props) == [c for c in header if c in props]
            assert all(isinstance(obj[k], str if v["type"] == "string" else (int, float)) for k, v in props.items())
            assert msg.log_time == round(float(obj["t_s"]) * 1e9)
            break


def test_csv_and_mcap_say_where_they_came_from_and_convert_both_ways(twin, tmp_path):
    d, _ = twin
    text = (d / "run.csv").read_text()
    record = text.splitlines()[:6]
    assert record[0] == "# format: walk2roll-log 1" and record[3].startswith("# spec_hash: 0x")
    back = tmp_path / "back.csv"
    r = run("convert", d / "run.mcap", back)
    assert r.returncode == 0, r.stderr
    assert back.read_bytes() == (d / "run.csv").read_bytes()      # CSV -> MCAP -> CSV: the same bytes
    again = tmp_path / "again.mcap"
    assert run("convert", d / "run.csv", again).returncode == 0
    chans, meta, _ = summary_of(again)
    assert chans["/telemetry"][3] == chans["/twin/truth"][3] == csv_rows(d / "run.csv")
    assert meta["walk2roll"] == summary_of(d / "run.mcap")[1]["walk2roll"]
    # analyze and plot read MCAP as CSV, and name the robot from the log's record
    a_csv = run("analyze", d / "run.csv", "--json", "--spec", SPEC)
    a_mcap = run("analyze", d / "run.mcap", "--json", "--spec", SPEC)
    assert a_csv.returncode == a_mcap.returncode == 0, a_mcap.stderr
    j1, j2 = json.loads(a_csv.stdout), json.loads(a_mcap.stdout)
    j1.pop("log"), j2.pop("log")
    assert j1 == j2 and j1["log_record"]["robot"] == "walk2roll-prototype"


@pytest.mark.slow
def test_plot_takes_names_from_the_log_and_says_when_a_log_has_none(twin, tmp_path):
    d, _ = twin
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()                   # no gait.yaml here: only the log can name the robot
    from w2r.host import logfile, plot
    log = logfile.load(str(d / "run.mcap"))
    states, robot, note = plot.names_of(log, None)
    assert robot == "walk2roll-prototype" and states[0] == "STOP" and note == ""
    bare = tmp_path / "bare.csv"
    bare.write_text("".join(x for x in (d / "run.csv").read_text().splitlines(keepends=True) if not x.startswith("#")))
    r = run("plot", bare, "-o", elsewhere / "q.png", cwd=elsewhere)
    assert r.returncode == 0 and "carries no record of its spec" in r.stderr, r.stderr
    r = run("analyze", bare, "--spec", SPEC)
    assert r.returncode == 0 and "carries no record of the spec it came from" in r.stderr


def test_the_hil_replays_a_log_with_its_record(twin, tmp_path):
    d, _ = twin
    from w2r.hil import recording
    rec = recording.load(str(d / "run.csv"))
    assert rec.t[0] == pytest.approx(0.03, abs=0.02) and any("spec_hash" in c for c in rec.comments)


@pytest.mark.slow
def test_monitor_udp_out_sends_every_frame_and_mcap_survives_sigkill(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "roll.csv"), speed=SPEED, loop=True, link=link)
    # --udp-out: a listener on loopback gets one JSON object per frame
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    port = sock.getsockname()[1]
    csv_path, mcap_path, raw = tmp_path / "m.csv", tmp_path / "m.mcap", tmp_path / "m.raw"
    r = run("monitor", link, "--spec", SPEC, "--plain", "--duration", "2", "--csv", csv_path, "--mcap", mcap_path,
            "--udp-out", f"127.0.0.1:{port}", "--raw", raw, timeout=120)
    assert r.returncode == 0, r.stderr
    sock.settimeout(0.5)
    got = []
    try:
        while True:
            got.append(json.loads(sock.recv(65536)))
    except socket.timeout:
        pass
    sock.close()
    header, rows = read_csv(csv_path)
    n = summary(r.stderr)["telemetry_rows"]
    assert len(got) == len(rows) == n > 20, r.stderr
    assert f"{n} frames sent to udp 127.0.0.1:{port}" in r.stderr
    assert [g["timestamp"] for g in got] == [float(x[0]) for x in rows]
    assert all(set(g) == {"timestamp", *header} for g in got)
    # the same session's MCAP, finished: every row
    chans, meta, _ = summary_of(mcap_path)
    assert chans["/telemetry"][3] == n and meta["walk2roll"]["firmware"]
    # decode of the session's capture: the same CSV bytes (the record too), and the MCAP
    out_csv, out_mcap = tmp_path / "d.csv", tmp_path / "d.mcap"
    r = run("decode", raw, "--csv", out_csv, "--mcap", out_mcap)
    assert r.returncode == 0, r.stderr
    assert out_csv.read_bytes() == csv_path.read_bytes()
    assert summary_of(out_mcap)[0]["/telemetry"] == chans["/telemetry"]
    assert summary_of(out_mcap)[0]["/events"] == chans["/events"]
    assert run("decode", raw).returncode == 2

    # SIGKILL mid-run: the MCAP has no summary, yet every complete chunk reads back
    killed_csv, killed = tmp_path / "k.csv", tmp_path / "k.mcap"
    bg = start("monitor", link, "--spec", SPEC, "--plain", "--csv", killed_csv, "--mcap", killed)
    wait_for(lambda: csv_rows(killed_csv) > 200, timeout=120, what="rows in the killed monitor's CSV")
    bg.send_signal(signal.SIGKILL)
    bg.proc.wait(timeout=30)
    from w2r.host import mcaplog
    got = mcaplog.load_records(str(killed))
    _, csv_rows_ = read_csv(killed_csv)
    assert not got.summary and got.truncated_at is not None
    assert len(got.rows) > 0 and got.rows == [row for row in csv_rows_[:len(got.rows)]]
    per_chunk = mcaplog.CHUNK_BYTES // 400 + 1    # a telemetry message is more than 400 bytes of JSON
    assert len(csv_rows_) - len(got.rows) <= per_chunk
    assert set(got.channels) >= {"/telemetry", "/events", "/faults"}
    # convert rebuilds a whole file (summary, index) from it
    fixed = tmp_path / "fixed.mcap"
    r = run("convert", killed, fixed)
    assert r.returncode == 0, r.stderr
    chans, _, _ = summary_of(fixed)
    assert chans["/telemetry"][3] == len(got.rows)
    r = run("plot", killed, "-o", tmp_path / "k.png")
    assert r.returncode == 0 and f"{len(got.rows)} rows" in r.stdout and "stops short at byte" in r.stdout, r.stdout


def test_a_damaged_or_cut_mcap_is_one_sentence(twin, tmp_path):
    d, _ = twin
    data = (d / "run.mcap").read_bytes()
    for name, body in (("head.mcap", data[:100]), ("flip.mcap", data[:5000] + bytes([data[5000] ^ 0xFF]) + data[5001:]),
                       ("junk.mcap", data[:8] + b"rubbish")):
        (tmp_path / name).write_bytes(body)
        r = run("analyze", tmp_path / name, "--spec", SPEC)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and name in r.stderr and "byte" in r.stderr, r.stderr
