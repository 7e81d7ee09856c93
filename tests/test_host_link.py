"""host/link.py's write on a real pseudo-terminal: a device that stops
reading is said as that, once the port has taken nothing for STALL_S."""
import os

import pytest

from w2r.host.link import Link, LinkLost


def test_a_device_that_never_reads_is_said_to_be_not_reading():
    master, slave = os.openpty()
    try:
        link = Link(os.ttyname(slave), 115200)
        try:
            with pytest.raises(LinkLost) as lost:
                link.write(b"\x55" * (1 << 20))     # far past what the pty holds
        finally:
            link.ser.close()
        assert str(lost.value) == f"{os.ttyname(slave)} stopped taking bytes (the device is not reading)"
    finally:
        os.close(master)
        os.close(slave)
