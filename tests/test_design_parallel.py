"""w2r-design search spreads its evaluation over the cores; the designs and
their figures must not depend on how many there are."""

import os

import pytest

from toolchains import skip_unless
from w2r.codegen.design import algorithm1, search


def test_evaluation_is_the_same_on_any_number_of_workers_and_chunks():
    legs = algorithm1.generate(260, seed=11)
    one = search.evaluate(legs, workers=1)
    two = search.evaluate(legs, workers=2)
    odd = search.evaluate(legs, workers=3, chunk=37)
    for k in one:
        assert one[k].tobytes() == two[k].tobytes() == odd[k].tobytes(), k
    assert len(one["J1_mm_rad"]) == 260


@pytest.mark.slow
def test_search_table_is_byte_identical_on_one_and_two_workers():
    # what `w2r-design search` writes (search.run, then csv_text): its
    # workers evaluate chunks while Algorithm 1 is still drawing, so the
    # table must not depend on which worker got which chunk, nor on how
    # the generator's batches fall across the chunks
    n = 2 * search.CHUNK + 77
    legs1, one = search.run(n, seed=5, workers=1)
    legs2, two = search.run(n, seed=5, workers=2)
    text = search.csv_text(one)
    assert text == search.csv_text(two)
    assert len(text.splitlines()) == n + 1
    ref = algorithm1.generate(n, seed=5)
    assert ref.keypoints.tobytes() == legs1.keypoints.tobytes() == legs2.keypoints.tobytes()
    assert search.evaluate(ref, workers=1)["J2_rad"].tobytes() == two["J2_rad"].tobytes()


@pytest.mark.slow
def test_cli_search_writes_the_same_file_on_one_core_and_on_two(tmp_path):
    # the command as a user runs it: pinned to one core it evaluates in its
    # own process, on two it starts workers; the file must not tell which
    import shutil
    import subprocess
    import sys
    skip_unless(shutil.which("taskset") and len(os.sched_getaffinity(0)) >= 2,
                "the test needs taskset (util-linux) and two cores")
    n = str(2 * search.CHUNK + 77)
    cmd = [sys.executable, "-m", "w2r.codegen.design.cli", "search", "-n", n, "--seed", "5", "-o"]
    one = subprocess.run(["taskset", "-c", str(min(os.sched_getaffinity(0)))] + cmd + [str(tmp_path / "one.csv")],
                         capture_output=True, text=True)
    two = subprocess.run(cmd + [str(tmp_path / "two.csv")], capture_output=True, text=True)
    assert one.returncode == 0 and two.returncode == 0, (one.stderr, two.stderr)
    assert (tmp_path / "one.csv").read_bytes() == (tmp_path / "two.csv").read_bytes()
    assert one.stdout == two.stdout.replace("two.csv", "one.csv")
