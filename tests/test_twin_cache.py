"""The twin's start-up shortcuts change nothing a user sees: the MJCF cache
(twin.mjcf.cached_mjcf) gives build_mjcf's bytes and follows the spec, the
explicit contact pairs step exactly as MuJoCo's own collision filtering
did, and the run summary computed from the streamed rows is the one the
written log gives."""

import dataclasses
import os
import re

import mujoco
import numpy as np
import pytest

from cli_runs import hil_run
from w2r.codegen import load_spec
from w2r.hil import session
from w2r.hil.twin import mjcf
from w2r.hil.twin.mjcf import World, build_mjcf, cached_mjcf

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SPEC = os.path.join(ROOT, "gait.yaml")


@pytest.fixture(scope="module")
def model():
    return load_spec(SPEC)


def test_cached_and_freshly_built_twin_write_the_same_csv(tmp_path):
    # First run: the cache is empty (the MJCF is built and stored); second
    # run: read from the cache. Same bytes, same summary.
    env = dict(os.environ, W2R_MJCF_CACHE=str(tmp_path / "mjcf"))
    out = []
    for k in range(2):
        r = hil_run("--physics", "--gait", SPEC, "--mode", "roll", "--duration", "2",
                    "--csv", tmp_path / ("run%d.csv" % k), env=env)
        assert r.returncode == 0, r.stderr
        out.append(r.stdout.replace("run%d.csv" % k, "run.csv"))
        assert len(os.listdir(tmp_path / "mjcf")) == 1
    assert (tmp_path / "run0.csv").read_bytes() == (tmp_path / "run1.csv").read_bytes()
    assert out[0] == out[1] and "twin: from " in out[0]


def test_cache_gives_build_mjcf_and_follows_the_spec(tmp_path, monkeypatch, model):
    monkeypatch.setenv("W2R_MJCF_CACHE", str(tmp_path))
    world = World(friction=0.7, step_mm=8, step_x_m=0.5)
    fresh = build_mjcf(model, world)
    assert cached_mjcf(model, world) == fresh      # a miss: built and stored
    assert cached_mjcf(model, world) == fresh      # a hit: the same text and meta
    assert len(os.listdir(tmp_path)) == 1
    # Another world, a heavier robot, another leg range: each its own entry,
    # each what build_mjcf gives for it.
    heavy = dataclasses.replace(model, robot=dict(model.robot, mass_kg=model.robot["mass_kg"] + 0.1))
    leg = dataclasses.replace(model.legs[0], range_deg=(-10.0, 40.0))
    narrow = dataclasses.replace(model, legs=(leg,) + tuple(model.legs[1:]))
    for m, w in ((model, World()), (heavy, world), (narrow, world)):
        got = cached_mjcf(m, w)
        assert got == build_mjcf(m, w) and got[0] != fresh[0]
    assert len(os.listdir(tmp_path)) == 4


def test_edited_spec_file_misses_the_cache(tmp_path, monkeypatch, default_spec_text):
    monkeypatch.setenv("W2R_MJCF_CACHE", str(tmp_path / "mjcf"))
    spec = tmp_path / "gait.yaml"
    spec.write_text(default_spec_text)
    before = cached_mjcf(load_spec(str(spec)), World())
    assert "chassis: 0.062" in default_spec_text
    spec.write_text(default_spec_text.replace("chassis: 0.062", "chassis: 0.082"))
    edited = load_spec(str(spec))
    after = cached_mjcf(edited, World())
    assert after != before and after == build_mjcf(edited, World())


def test_a_damaged_cache_entry_is_rebuilt(tmp_path, monkeypatch, model):
    monkeypatch.setenv("W2R_MJCF_CACHE", str(tmp_path))
    good = cached_mjcf(model, World())
    (entry,) = tmp_path.iterdir()
    entry.write_bytes(b"not a pickle")
    assert cached_mjcf(model, World()) == good


def test_bad_world_options_read_as_before_through_the_cache(tmp_path, monkeypatch, model):
    monkeypatch.setenv("W2R_MJCF_CACHE", str(tmp_path))
    with pytest.raises(ValueError, match=r"friction 0 must be in \(0, 5\]"):
        cached_mjcf(model, World(friction=0))


def test_the_key_covers_everything_build_mjcf_reads(model):
    # build_mjcf may read only what model_inputs hands the key: a model
    # that refuses every other attribute still builds the same XML.
    keyed = {"path", "geometry", "robot", "plant", "imu", "legs", "twin"}
    assert {f.name for f in dataclasses.fields(model)} >= keyed

    class OnlyKeyed:
        def __getattr__(self, name):
            if name not in keyed:
                raise AssertionError("build_mjcf reads model.%s, which the cache key does not cover" % name)
            return getattr(model, name)

    assert build_mjcf(OnlyKeyed(), World()) == build_mjcf(model, World())


def _filtered(xml):
    """The same robot with MuJoCo's own collision filtering instead of the
    explicit pairs: every geom collides by type, the legs excluded from
    each other, the ground's friction by priority, island discovery on."""
    xml = re.sub(r'\s*<pair [^>]*/>', "", xml)
    xml = xml.replace('<flag island="disable" />', "")
    xml = xml.replace('contype="0" conaffinity="0"', 'contype="1" conaffinity="1"')
    xml = xml.replace('<geom name="floor"', '<geom name="floor" priority="1"')
    xml = xml.replace('<geom name="step"', '<geom name="step" priority="1"')
    return xml.replace("<contact>", '<contact>\n    <exclude body1="front_leg" body2="rear_leg" />')


@pytest.mark.parametrize("world", [World(), World(step_mm=8, step_x_m=0.1, friction=0.7)])
def test_explicit_contact_pairs_step_like_the_filtered_model(model, world):
    xml, meta = build_mjcf(model, world)
    assert "<pair " in xml and "<exclude " not in xml
    models = [mujoco.MjModel.from_xml_string(x) for x in (xml, _filtered(xml))]
    datas = [mujoco.MjData(m) for m in models]
    hinges = [models[0].joint(n).dofadr[0] for n in ("front_hinge", "rear_hinge")]
    for m, d in zip(models, datas):
        mujoco.mj_resetDataKeyframe(m, d, 0)
    contacts = 0
    for k in range(4000):
        # legs swung open and shut against the ground: the robot rocks,
        # rolls and lands on its capsules (and, with the step, on that)
        tau = 0.6 * np.sign(np.sin(2 * np.pi * k / 700.0)) * np.array([1.0, 1.0 if k % 1400 < 900 else -1.0])
        for d in datas:
            d.qfrc_applied[hinges] = tau
            mujoco.mj_step(models[0] if d is datas[0] else models[1], d)
        a, b = datas
        assert a.ncon == b.ncon
        assert np.array_equal(a.contact.geom, b.contact.geom)   # the same pairs, in the same order
        assert np.array_equal(a.qpos, b.qpos) and np.array_equal(a.qvel, b.qvel), k
        contacts += a.ncon
    assert contacts > 4000
    assert abs(datas[0].qpos[2]) > 0.5  # it pitched well away from upright


def test_streamed_summary_is_the_written_logs(tmp_path, model):

    class Args:
        friction = slope_deg = step = imu_noise = None
        seed = 1
        loop = False
        fault = []
        serial_noise = 0.0
        sanitize = self_test_sketch = False
        physics = True

    emu = session.make_emulator(Args, None, model, SPEC, history=True)
    out = tmp_path / "walk.csv"
    with session.AtomicCsv(str(out)) as sink:
        result = session.replay(emu, [(0.0, "walk"), (2.5, "roll")], 4.0, sink=sink)
    state = emu.dev.twin_state()
    streamed = session.twin_summary(str(out), model, SPEC, state, log=result.log)
    assert result.log is not None and result.log.n == result.rows
    assert streamed == session.twin_summary(str(out), model, SPEC, state)
    assert "walk cycles" in streamed
