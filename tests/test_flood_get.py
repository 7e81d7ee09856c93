"""Issue 27: during a serial flood at 1x, 2 of 4 `w2r-host get`s failed
with "went away: Write timeout". Another program writing to the device as
fast as it reads keeps the port's queue full; the device still reads at its
baud rate, so the host's command must get in (it says the device is not
reading only when the queue does not drain)."""
import os
import select
import threading

import pytest

from test_host_helpers import ROOT, SPEC, run
from w2r.hil.pytest_plugin import hil_serve  # noqa: F401  (fixture)

REC = os.path.join(ROOT, "hil", "recordings")


def _gets_during_a_flood(link, blocking):
    """8 `get`s while another writer floods the link; (answers, bytes flooded).
    Non-blocking: the issue's writer, pushing garbage as fast as the port
    takes it and waiting for room, the queue full all the while. Blocking:
    each write waits in the kernel, holding the tty's write lock, for room
    the device frees at its baud rate."""
    stop = threading.Event()
    fd = os.open(link, os.O_WRONLY | os.O_NOCTTY | (0 if blocking else os.O_NONBLOCK))
    flooded = [0]

    def flood():
        junk = b"\x55" * 4096
        while not stop.is_set():
            if not blocking and not select.select([], [fd], [], 0.2)[1]:
                continue
            try:
                flooded[0] += os.write(fd, junk)
            except BlockingIOError:
                pass
            except OSError:
                return

    th = threading.Thread(target=flood, daemon=True)
    th.start()
    try:
        answers = [run("get", link, "pid.front.kp", "--spec", SPEC, timeout=120) for _ in range(8)]
    finally:
        stop.set()
        th.join(timeout=30)   # the serve reads on: a blocked flooder's last write returns
        os.close(fd)
    assert flooded[0] > 16 * 1024, flooded[0]
    for r in answers:
        assert r.returncode == 0, r.stderr
        assert r.stdout.startswith("pid.front.kp = 0.16"), r.stdout
    return answers, flooded[0]


@pytest.mark.slow
def test_get_answers_while_another_writer_floods_the_link(hil_serve, tmp_path):
    # 8 of them: before, about 1 in 4 failed (6 of 8 in one run)
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "upright.csv"), speed=1, loop=True, link=link)
    _gets_during_a_flood(link, blocking=False)


@pytest.mark.slow
def test_get_answers_while_a_blocking_writer_floods_the_link(hil_serve, tmp_path):
    # the blocking writer starved `get` before the serve read its pty whenever it had bytes
    link = str(tmp_path / "tty")
    dev = hil_serve(os.path.join(REC, "upright.csv"), speed=1, loop=True, link=link)
    _, flooded = _gets_during_a_flood(link, blocking=True)
    # what the bridge could not take is said, not silently lost
    assert dev.stop() == 0
    said = [x for x in dev.stdout_lines if x.startswith("host input: ")]
    assert len(said) == 1 and said[0].endswith(" bytes dropped (not frames, while the USB bridge's buffer was full)")
    assert 0 < int(said[0].split()[2]) <= flooded, said
