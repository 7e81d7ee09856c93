"""RowMaker.line (one format string, used by the headless HIL) must equal the
joined columns of RowMaker.row (used by the monitor and decode)."""
import random
import struct

from w2r.codegen import default_spec_path, load_spec
from w2r.codegen.protocol import layout_dict
from w2r.host.rows import RowMaker


def test_line_equals_joined_row():
    layout = layout_dict(load_spec(default_spec_path()))
    rm = RowMaker(layout)
    tel = layout["messages"]["telemetry"]
    st = struct.Struct(tel["format"])
    rnd = random.Random(7)
    limits = {"B": (0, 255), "H": (0, 65535), "h": (-32768, 32767), "I": (0, 2**32 - 1)}
    for _ in range(2000):
        vals = [rnd.randint(*limits[c]) for c in tel["format"][1:]]
        payload = st.pack(*vals)
        seq = rnd.randint(0, 255)
        assert rm.line(seq, payload) == ",".join(rm.row(seq, payload))
