"""The renderer's fast Python literal for w2r_protocol.py (issue 11) is the
text pprint.pformat gives, beyond the shapes the default spec and the corpus
happen to hold."""
import pprint

from w2r.codegen import load_spec, protocol, render
from conftest import ROOT


def _layout():
    return protocol.layout_dict(load_spec(f"{ROOT}/gait.yaml"))


def test_the_protocol_literal_is_pprints():
    layout = _layout()
    # the shapes pprint breaks differently: unsorted keys at every depth,
    # strings longer than a line, empty and one-item lists, tuples, None,
    # floats, nesting deeper than the layout's
    layout["zz_unsorted"] = {"b": [1, 2.5, None], "a": {"y": (), "x": (1,)}, "c": []}
    layout["long_text"] = [["n", "word " * 40], "x" * 150]
    layout["deep"] = {"k%02d" % i: {"inner": list(range(i)), "t": ("a", i)} for i in range(12, 0, -1)}
    for value in (_layout(), layout, layout["deep"], [layout["long_text"]] * 3, {}):
        assert render._pyrepr(value) == pprint.pformat(value, width=100, sort_dicts=True)
