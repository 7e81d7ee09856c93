import os
import signal
import sys

import pytest
from hypothesis import settings as _hyp_settings

# Property tests draw the same examples on every run (seeded from each
# test's name): a red CI is reproducible on any machine, and a green one
# does not turn red by the luck of the draw. W2R_HYPOTHESIS=explore draws
# fresh examples (and keeps Hypothesis's example database) for a hunt.
_hyp_settings.register_profile("w2r", derandomize=True, database=None, print_blob=True)
_hyp_settings.register_profile("explore", print_blob=True)
_hyp_settings.load_profile("explore" if os.environ.get("W2R_HYPOTHESIS") == "explore" else "w2r")

# A suite started in the background of a non-interactive shell (CI runners,
# `make test &`) inherits SIGINT ignored, and an ignored signal survives
# exec into every tool a test starts, so the Ctrl-C tests could not
# interrupt them. A handler here (pytest and each xdist worker import this
# file) is reset to the default at exec, so the tools see Ctrl-C as a user's
# terminal delivers it.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

# Every tool a test starts is a fresh interpreter: with
# PYTHONDONTWRITEBYTECODE set (some shells and CI images set it) each one
# would compile the package's modules from source again (~0.1 s of CPU per
# process on a fresh clone, a few thousand processes a run). The suite runs
# them as a user's installation does, writing __pycache__ (git-ignored).
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
sys.dont_write_bytecode = False

# The build caches (native HIL libraries, firmware test programs, Jinja
# bytecode, fitted geometry: w2r.hil.build.shared_cache) are keyed by the
# bytes of their inputs, so the tests share the user's: an unchanged tree
# rebuilds nothing. Pinned here, before _private_layout_cache below moves
# $XDG_CACHE_HOME (which those caches would otherwise follow into a fresh
# directory each session). W2R_CACHE=/empty/dir runs the suite cold, as on
# a clean CI machine.
if not os.environ.get("W2R_CACHE"):
    os.environ["W2R_CACHE"] = os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "w2r")
# matplotlib's font list would otherwise follow $XDG_CACHE_HOME into each
# worker's fresh folder and be rebuilt there (~0.5 s of CPU a worker); it
# depends only on the fonts installed, so the suite keeps one beside its builds.
os.environ.setdefault("MPLCONFIGDIR", os.path.join(os.environ["W2R_CACHE"], "matplotlib"))


@pytest.fixture(scope="session", autouse=True)
def _private_layout_cache(tmp_path_factory):
    # w2r-codegen stores protocol layouts under $XDG_CACHE_HOME/w2r/layouts:
    # the tests (and every tool they start) use their own, not the user's.
    old = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("xdg-cache"))
    yield
    if old is None:
        os.environ.pop("XDG_CACHE_HOME", None)
    else:
        os.environ["XDG_CACHE_HOME"] = old


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def default_spec_text():
    with open(os.path.join(ROOT, "gait.yaml"), encoding="utf-8") as fh:
        return fh.read()


# The longest tests of each tier (bench/bench_suite.py --audit), run first:
# with xdist a run ends when its last worker does, so a long test started
# late leaves the other cores idle behind it. Longest first, the last tests
# a worker takes are short ones (`make test` uses --dist worksteal: an idle
# worker takes the tail of a busy one's queue). A test not named here runs
# in its usual place; the order is otherwise pytest's. A tier's run skips
# the other tier's names.
LONGEST_FIRST = (
    # make test
    "tests/test_host_hil.py::test_live_view_against_the_hil_says_loop_time_is_not_measured",
    "tests/test_firmware_4809.py::test_the_build_prints_its_size_line_and_fits",
    "tests/test_field.py::test_a_power_cut_at_any_byte_of_a_save_leaves_the_old_set_or_the_new_one",
    "tests/test_twin_physics.py::test_resting_robot_reads_gravity_on_the_mounting_axes",
    # make test-slow
    "tests/test_demo.py::test_demo_leaves_csv_and_plot",
    "tests/test_codegen_corpus.py::test_corpus",
    "tests/test_hil_firmware.py::test_sanitizer_build_does_report_a_bug",
    "tests/test_examples.py::test_the_state_over_the_back_rolls_on_a_member_robust_roll_loses",
    "tests/test_host_layouts.py::test_host_decodes_from_another_folder_by_the_device_hash",
    "tests/test_field.py::test_bringup_names_swapped_legs_a_dead_encoder_a_fighting_pair_and_an_upside_down_board",
    "tests/test_examples.py::test_walking_robot_walks_and_holds_on_a_roll_request",
    "tests/test_simulate_top.py::test_the_best_design_and_the_references_are_simulated",
    "tests/test_twin_fit.py::test_fit_reads_a_monitor_log_with_a_restart_gaps_and_noise",
    "tests/test_link_timeout.py::test_monitor_heartbeats_then_lost_link_on_the_emulated_device",
    "tests/test_tune.py::test_dask_cluster_via_scheduler_survives_a_killed_worker",
    "tests/test_tune.py::test_ctrl_c_with_a_local_cluster_is_one_line_and_nothing_written",
    "tests/test_progress.py::test_first_build_and_a_long_hil_run_show_progress_on_a_terminal_only",
)


def pytest_collection_modifyitems(config, items):
    def rank(item):
        test = item.nodeid.split("[", 1)[0]      # every parameter of a named test
        return LONGEST_FIRST.index(test) if test in LONGEST_FIRST else len(LONGEST_FIRST)
    items.sort(key=rank)    # stable: the rest keep their order
