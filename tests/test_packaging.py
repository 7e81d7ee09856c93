"""`pip install` of the project is quiet: no setuptools warnings (license,
data folders), and the wheel carries every data file the tools need."""
import os
import subprocess
import sys
import zipfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_wheel_builds_without_warnings_and_ships_the_data(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", ROOT, "--no-deps", "-w", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    noise = [ln for ln in (r.stdout + r.stderr).splitlines()
             if "Warning" in ln and "Location" not in ln]   # (the pip index's own notices)
    assert noise == [], "\n".join(noise)
    wheel = next(p for p in os.listdir(tmp_path) if p.endswith(".whl"))
    names = set(zipfile.ZipFile(tmp_path / wheel).namelist())
    tracked = subprocess.run(["git", "ls-files", "hil/native", "hil/recordings", "codegen/templates"], cwd=ROOT,
                             capture_output=True, text=True).stdout.split()
    assert tracked
    missing = []
    for path in tracked:
        top, rest = path.split("/", 1)
        if f"w2r/{top}/{rest}" not in names:
            missing.append(path)
    assert missing == []
    meta = next(n for n in names if n.endswith("METADATA"))
    text = zipfile.ZipFile(tmp_path / wheel).read(meta).decode()
    assert "License-Expression: MIT" in text
