"""The twin's film as a film (issue 24): `w2r-hil run --physics --film
roll.gif` plays the run at the stated speed (read back frame by frame with
Pillow), and the still strip's frames span one period of the motion."""
import pytest
from PIL import Image

from cli_runs import hil_run, rows
from test_host_helpers import ROOT, SPEC, run
from w2r.codegen import load_spec
from w2r.hil import movie
from w2r.hil.film import render_film

MODEL = load_spec(SPEC)


@pytest.fixture(scope="module")
def rolled(tmp_path_factory):
    d = tmp_path_factory.mktemp("film")
    r = hil_run("--physics", "--gait", SPEC, "--mode", "roll", "--duration", "5", "--csv", d / "roll.csv",
                "--film", d / "roll.gif", "--film-speed", "2", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return d, r


def test_gif_plays_the_run_at_the_stated_speed(rolled):
    d, r = rolled
    t = [float(x["t_s"]) for x in rows(d / "roll.csv")]
    im = Image.open(d / "roll.gif")
    frames = im.n_frames
    durations = []
    for k in range(frames):
        im.seek(k)
        durations.append(im.info["duration"])
    # 2 robot seconds per film second at 20 frames/s: a frame per 0.1 s of the run
    assert frames == int((t[-1] - t[0]) * movie.FPS / 2 + 1e-9) + 1
    assert set(durations) == {1000 // movie.FPS}
    film_s = sum(durations) / 1000
    assert film_s == pytest.approx((t[-1] - t[0]) / 2, abs=1.0 / movie.FPS)
    assert f"{frames} frames at {movie.FPS} frames/s: {film_s:.2f} s of film, played at 2x" in r.stdout
    # the robot moves across the frames: they are not all the same picture
    im.seek(0)
    first = im.convert("RGB").tobytes()
    im.seek(frames // 2)
    assert im.convert("RGB").tobytes() != first


def test_same_log_same_gif(rolled, tmp_path):
    d, _ = rolled
    a = render_film(str(d / "roll.csv"), MODEL, tmp_path / "a.gif", speed=5)
    render_film(str(d / "roll.csv"), MODEL, tmp_path / "b.gif", speed=5)
    assert (tmp_path / "a.gif").read_bytes() == (tmp_path / "b.gif").read_bytes()
    assert Image.open(tmp_path / "a.gif").n_frames == len(a) and "played at 5x" in a.text


@pytest.mark.slow
def test_strip_spans_one_revolution_unless_told(rolled, tmp_path):
    d, _ = rolled
    data = rows(d / "roll.csv")
    t = [float(x["t_s"]) for x in data]
    pitch = [float(x["world_pitch_deg"]) for x in data]
    times = render_film(str(d / "roll.csv"), MODEL, tmp_path / "strip.png")
    assert len(times) == 8 and "over one revolution" in times.text
    steps = [b - a for a, b in zip(times, times[1:])]
    # Each frame takes the first row at or after its (evenly spaced) instant,
    # so it lies less than one row gap after it, and two frames' step differs
    # from the instants' by less than a gap either way. The gap is the log's
    # own: rows come every 10 ms, but a pass that runs long (loop() takes
    # virtual time) moves a frame by a tick, 9 and 11 ms gaps beside it.
    gap = max(b - a for a, b in zip(t, t[1:]))
    assert gap <= 0.012, gap
    assert set(times) <= set(t)
    assert max(steps) - min(steps) < 2 * gap
    # eight steps make one turn of the body: the frame after the last would be the first pose again
    span = 8 * (sum(steps) / len(steps))
    k0 = t.index(times[0])
    k1 = min(range(len(t)), key=lambda k: abs(t[k] - (times[0] + span)))
    assert pitch[k0] - pitch[k1] == pytest.approx(360.0, abs=20.0)
    every = render_film(str(d / "roll.csv"), MODEL, tmp_path / "every.png", every_s=0.25)
    assert [round(b - a, 2) for a, b in zip(every, every[1:])] == [0.25] * (len(every) - 1)
    assert "--film-every" in every.text


def test_one_distance_and_one_cot_to_quote(rolled):
    """The run's summary, analyze, the film's and the trajectory's titles give one distance (issue 24: 2.528
    against 2.475 m before), and the summary says which CoT to quote."""
    import re

    from w2r.host import logfile
    from w2r.host.trajectory import run_title
    d, r = rolled
    said = re.search(r"distance (\d+\.\d+) m", r.stdout).group(1)
    assert f" {said} m forward from " in run_title(logfile.load(str(d / "roll.csv")))
    a = run("analyze", d / "roll.csv", "--spec", SPEC)
    assert float(re.search(r"^distance +(\d+\.\d+) m", a.stdout, re.M).group(1)) == pytest.approx(float(said), abs=5e-4)
    cot = [line for line in r.stdout.splitlines() if "CoT" in line]
    assert len(cot) == 1 and re.search(r"CoT \d+\.\d+ by eq\. \(5\) .*the one to quote", cot[0]), cot
    assert "the one to quote" in a.stdout.split("CoT eq. (5)")[1].splitlines()[0]
    assert "not comparable" in a.stdout.split("CoT power")[1].splitlines()[0]


@pytest.mark.slow
def test_mp4_through_ffmpeg_reads_back_frame_by_frame(tmp_path):
    """`--film roll.mp4` where ffmpeg is installed (.ci/run installs it): the
    frames ffmpeg decodes are the GIF's pictures, as many, at the same rate."""
    import json
    import subprocess

    import numpy as np

    from toolchains import require_tool
    ffmpeg = require_tool("ffmpeg", install="apt-get install ffmpeg")
    ffprobe = require_tool("ffprobe", install="apt-get install ffmpeg")
    r = hil_run("--physics", "--gait", SPEC, "--mode", "roll", "--duration", "3", "--csv", tmp_path / "roll.csv",
                "--film", tmp_path / "roll.mp4", "--film-speed", "2", cwd=ROOT)
    assert r.returncode == 0, r.stderr
    probe = json.loads(subprocess.run(
        [ffprobe, "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
         "stream=codec_name,width,height,r_frame_rate,nb_read_frames", "-of", "json", str(tmp_path / "roll.mp4")],
        capture_output=True, text=True, check=True).stdout)["streams"][0]
    gif = render_film(str(tmp_path / "roll.csv"), MODEL, tmp_path / "roll.gif", speed=2)
    n = len(gif)
    assert probe["codec_name"] == "h264" and probe["r_frame_rate"] == f"{movie.FPS}/1"
    assert (probe["width"], probe["height"]) == movie.SIZE
    assert int(probe["nb_read_frames"]) == n
    assert f"{n} frames at {movie.FPS} frames/s" in r.stdout
    w, h = movie.SIZE
    raw = subprocess.run([ffmpeg, "-v", "error", "-i", str(tmp_path / "roll.mp4"), "-f", "rawvideo", "-pix_fmt",
                          "rgb24", "-"], capture_output=True, check=True).stdout
    decoded = np.frombuffer(raw, np.uint8).reshape(n, h, w, 3).astype(int)
    im = Image.open(tmp_path / "roll.gif")
    for k in (0, n // 2, n - 1):
        im.seek(k)
        want = np.asarray(im.convert("RGB"), dtype=int)
        # H.264 in 4:2:0 is lossy: the same picture within a few levels on average
        assert np.abs(decoded[k] - want).mean() < 6, k
    assert np.abs(decoded[0] - decoded[n // 2]).mean() > 1     # and the robot moves
