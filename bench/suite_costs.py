"""pytest plugin for bench/bench_suite.py --audit: each test's CPU (the
worker's own and its finished children's: the tools a test starts) and wall
time, with whether it is marked slow, written per xdist worker as JSON."""

import json
import os
import resource
import time

import pytest

_rows = []


def _cpu():
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    start, wall0, cpu0 = time.time(), time.perf_counter(), _cpu()
    yield
    _rows.append({"test": item.nodeid, "cpu": _cpu() - cpu0, "wall": time.perf_counter() - wall0,
                  "start": start, "worker": os.environ.get("PYTEST_XDIST_WORKER", "main"),
                  "slow": item.get_closest_marker("slow") is not None})


def pytest_sessionfinish(session, exitstatus):
    out = os.environ.get("W2R_SUITE_COSTS")
    if out:
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        with open(os.path.join(out, "costs-%s.json" % worker), "w") as f:
            json.dump(_rows, f)
