"""The Quick-start main job (`make demo`) end to end, sped up."""
import csv
import os
import subprocess
import sys


def test_demo_leaves_csv_and_plot(tmp_path):
    r = subprocess.run([sys.executable, "-m", "w2r.hil.demo", "--speed", "8", "--plain", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr
    assert r.stdout.startswith("demo: serving the firmware")
    assert "serial device: /dev/pts/" in r.stdout
    with open(tmp_path / "roll.csv", newline="") as fh:
        rows = list(csv.DictReader(l for l in fh if not l.startswith("#")))
    assert len(rows) >= 700          # ~8.4 s of robot time at 100 Hz
    states = {row["state"] for row in rows}
    assert {"S1", "S2", "S3"} <= states
    assert os.path.getsize(tmp_path / "roll.png") > 10_000
    assert "rolls" in r.stdout and "forward" in r.stdout
