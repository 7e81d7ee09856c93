"""The robot of a spec as a planar MuJoCo model (MJCF text).

    xml, meta = build_mjcf(model, World(friction=0.5))

Built from the validated spec and nothing else (geometry, legs, robot
masses, imu.position_mm, plant), so a change to gait.yaml changes the robot.
Same inputs give the same bytes.

Frames (SI units). World: x forward (the paper's forward rolling direction),
z up, y lateral; we look along +y, so forward rolling is clockwise. Root body
`body`: its origin is the body-box centre, its axes x forward, z up (the
spec's geometry frame has y forward: spec (y, z) -> model (x, z)). The body
moves in the x-z plane only: slides `root_x`, `root_z` and the hinge
`root_pitch` about -y, so qpos[root_pitch] is the paper's theta directly
(0 upright, forward rolling decreases it; pitch_sign = +1). qpos[root_x],
qpos[root_z] are the world position of the body origin; the keyframe `init`
stands the closed robot on its feet at rest.

Legs: bodies `front_leg`, `rear_leg` hinged at geometry.joint_mm (rear
mirrored). The front hinge turns about -y and the rear about +y, so for both
legs qpos = opening angle (0 closed, + opening): the front foot swings
forward, the rear foot backward, and opened by 45 deg the upper parts make
the paper's 70 mm circle over the top. Each leg's contact surface is a chain
of capsules whose outer surface follows r(phi) (codegen.design.profile
.leg_points, the evaluator w2r-design uses). Hard stops at range_deg are the
joint limits. The motor model (native twin) applies its torque on the hinge
dof (qfrc_applied or the `*_motor` actuators, gear 1), so the leg feels the
ground and the body the reaction; the hinges carry the reflected rotor
inertia as armature and no damping (the motor model owns the losses).

Mass (paper, Section IV.A): empty chassis, front legs, rear legs from
robot.masses_kg; the rest of robot.mass_kg (motors, board, batteries) is one
point mass in the body, placed so the closed robot's CoM is geometry.com_mm
(the paper set its CoM to the design target with the battery position).

Why the numerical settings (see also hil/README.md):
- timestep 1 ms (World.timestep_s): the legs' contact time constant below is
  5 ms, and MuJoCo wants solref's time constant at least twice the step; the
  fastest mechanical mode is the leg on its hard stop against the armature.
- integrator implicitfast: implicit in the velocity-dependent forces, stable
  with stiff soft contacts at this step; energy-conserving when nothing
  dissipates (the twin's energy test holds it to that).
- contact solref (0.005, 1): 5 ms time constant, critically damped, so a
  dropped or rolling robot does not bounce (ABS on wood barely rebounds);
  solimp (0.9, 0.95, 0.001), MuJoCo's default impedance: about 1 mm of
  penetration under the robot's weight with two feet down.
- condim 3: sliding friction only; the paper's analysis is rigid rolling
  without rolling resistance. The contact friction is the floor's.
- contacts as explicit pairs: every ground geom (floor, step) with every
  robot geom (body box, each capsule), and nothing else (contype and
  conaffinity 0 on every geom). MuJoCo's own filters already dropped every
  other pair (a leg never touches the body it hangs on, the two legs are
  excluded from each other), so the contacts, their order and their
  parameters are the ones its broadphase and midphase found, at a fifth less
  cost per step, and the same bits (tests/test_twin_cache.py steps both
  forms side by side). MuJoCo's island discovery is off for the same
  reason: one robot is one island, and the solver gives the same bits.
"""
from __future__ import annotations

import functools
import math

# numpy, ElementTree and the leg evaluator are imported where the model is
# built: a warm `w2r-hil run --physics` takes the MJCF from the cache
# (cached_mjcf) and never needs them.

GRAVITY = 9.81                 # m/s^2
BODY_DEPTH_MM = 109.0          # paper IV.A: 110 x 113 x 109 mm (length x height x depth)
CAPSULE_RADIUS_MM = 2.0        # chosen: the legs' printed outer edges, ~4 mm thick
CAPSULES_PER_LEG = 24          # chosen: chord sag under 0.3 mm on the 38-70 mm radii
SOLIMP = (0.9, 0.95, 0.001)    # MuJoCo's default impedance curve
# The spec's twin: section where it is silent (gait.yaml's parameters: gives
# each figure's basis and interval): floor friction (dry ABS on wood), the
# contact and hard-stop time constant [s] and damping ratio (MuJoCo solref),
# the IMU's pitch misalignment.
TWIN_DEFAULTS = {"floor_friction": 0.5, "contact_timeconst_s": 0.005, "contact_dampratio": 1.0,
                 "imu_tilt_deg": 0.0,
                 # the board's sensing and supply (hil/native/twin.cpp); 0: off, the ideal board
                 "imu_accel_bias_g": 0.0, "imu_gyro_bias_dps": 0.0, "imu_accel_delay_periods": 0.0,
                 "imu_gyro_delay_periods": 0.0, "gear_backlash_deg": 0.0, "battery_internal_ohm": 0.0}
SOLREF = (TWIN_DEFAULTS["contact_timeconst_s"], TWIN_DEFAULTS["contact_dampratio"])
DEFAULT_FRICTION = TWIN_DEFAULTS["floor_friction"]
DEFAULT_TIMESTEP_S = 0.001
STEP_LENGTH_M = 2.0            # a step is a plateau this long, so the robot stays on it
LEG_NAMES = ("front", "rear")


class World:
    """What the robot stands on. A slope tilts gravity (not the floor): the
    floor stays z = 0, x runs along the slope, uphill is +x.

    Immutable, compared and hashed by value, repr'd by its fields (the MJCF
    cache key holds the repr): a dataclass in all but the import, which a
    warm `w2r-hil run --physics` (no w2r.codegen model) does not pay."""
    FIELDS = ("friction", "slope_deg", "step_mm", "step_x_m", "timestep_s")
    __slots__ = FIELDS

    def __init__(self, friction: float = DEFAULT_FRICTION, slope_deg: float = 0.0,
                 step_mm=None,       # step height, or None for flat ground
                 step_x_m=None,      # x of the step's near edge
                 timestep_s: float = DEFAULT_TIMESTEP_S):
        for name, value in zip(self.FIELDS, (friction, slope_deg, step_mm, step_x_m, timestep_s)):
            object.__setattr__(self, name, value)

    def _values(self):
        return tuple(getattr(self, name) for name in self.FIELDS)

    def __setattr__(self, name, value):
        raise AttributeError("World is immutable (cannot assign to field %r)" % name)

    def __eq__(self, other):
        return self._values() == other._values() if type(other) is World else NotImplemented

    def __hash__(self):
        return hash(self._values())

    def __repr__(self):
        return "World(%s)" % ", ".join("%s=%r" % (name, getattr(self, name)) for name in self.FIELDS)

    def check(self) -> None:
        """Raise ValueError with one sentence naming the bad option."""
        if not (math.isfinite(self.friction) and 0 < self.friction <= 5):
            raise ValueError(f"friction {self.friction:g} must be in (0, 5]")
        if not (math.isfinite(self.slope_deg) and abs(self.slope_deg) < 45):
            raise ValueError(f"slope {self.slope_deg:g} deg must be within (-45, 45)")
        if (self.step_mm is None) != (self.step_x_m is None):
            raise ValueError("a step needs both its height (mm) and its position (m)")
        if self.step_mm is not None:
            if not (math.isfinite(self.step_mm) and 0 < self.step_mm <= 100):
                raise ValueError(f"step height {self.step_mm:g} mm must be in (0, 100]")
            if not (math.isfinite(self.step_x_m) and 0.1 <= self.step_x_m <= 100):
                raise ValueError(f"step position {self.step_x_m:g} m must be in [0.1, 100] "
                                 "(ahead of the robot, clear of its 55 mm half-length)")
        if not (math.isfinite(self.timestep_s) and 1e-5 <= self.timestep_s <= SOLREF[0] / 2):
            raise ValueError(f"physics time step {self.timestep_s:g} s must be in [1e-05, {SOLREF[0] / 2:g}] "
                             "(the contact time constant must span at least two steps)")


def twin_figures(model) -> dict:
    """The spec's twin: section over TWIN_DEFAULTS (a model or its SpecView)."""
    out = dict(TWIN_DEFAULTS)
    out.update({k: float(v) for k, v in (getattr(model, "twin", None) or {}).items() if v is not None})
    return out


def _parallel(m, d):
    """Inertia tensor of a point mass m at offset d (3,) about the origin."""
    import numpy as np
    d = np.asarray(d, dtype=float)
    return m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))


def _leg_mass_points(geometry, leg, n):
    """Leg mass spread evenly along its contact curve (model x, z in m):
    only the outer edges carry the profile, the middle is light bracing (IV.A)."""
    import numpy as np
    from w2r.codegen.design.profile import leg_points
    pts = leg_points(geometry, leg, 0.0, n + 1) / 1000.0
    seg = np.diff(pts, axis=0)
    w = np.hypot(seg[:, 0], seg[:, 1])
    return 0.5 * (pts[1:] + pts[:-1]), w / w.sum()


@functools.lru_cache(maxsize=64)
def _leg_layout(shape, leg, kg):
    """CoM (model frame, m) and inertia tensor (about it) of one leg of
    mass kg: ~400 point masses summed in order, 8 ms a twin run, so each
    shape is summed once per process (a fit's or tune's trials share it).
    The tensor is returned read-only: callers share it."""
    import numpy as np
    half_depth = BODY_DEPTH_MM / 2000.0
    mid, frac = _leg_mass_points(shape, leg, 4 * CAPSULES_PER_LEG)
    m = kg * frac
    com = (m[:, None] * mid).sum(axis=0) / m.sum()
    inertia = np.zeros((3, 3))
    for mi, (x, z) in zip(m, mid - com):
        # the two outer edge plates, one at each side of the robot
        for y in (-half_depth, half_depth):
            inertia += _parallel(mi / 2, (x, y, z))
    inertia.flags.writeable = False
    return {"com_m": (float(com[0]), float(com[1])), "inertia": inertia}


def mass_layout(model) -> dict:
    """Masses, CoMs (model frame, m) and inertia tensors (about each CoM) of
    the body and both legs of a closed robot."""
    import numpy as np
    g = model.geometry
    robot = model.robot
    parts = robot["masses_kg"]
    total = float(robot["mass_kg"])
    leg_kg = {"front": float(parts["front_legs"]), "rear": float(parts["rear_legs"])}
    # the legs' own layout depends on their shape and mass only (not on
    # the CoM a fit or a tune moves): the geometry without it is the key
    from dataclasses import replace
    legs = {leg: {"mass_kg": leg_kg[leg], **_leg_layout(replace(g, y_G=0.0, z_G=0.0), leg, leg_kg[leg])}
            for leg in LEG_NAMES}
    chassis = float(parts["chassis"])
    rest = total - chassis - leg_kg["front"] - leg_kg["rear"]
    target = np.array([g.y_G, g.z_G]) / 1000.0
    if rest > 1e-9:
        moment = total * target - sum(legs[n]["mass_kg"] * np.array(legs[n]["com_m"]) for n in LEG_NAMES)
        rest_pos = moment / rest
    else:
        rest, rest_pos = 0.0, np.zeros(2)
    w, h = g.body_width_mm / 1000.0, g.body_height_mm / 1000.0
    d = BODY_DEPTH_MM / 1000.0
    # the empty chassis as a uniform box (a choice: printed walls and floor)
    box = chassis / 12.0 * np.diag([d**2 + h**2, w**2 + h**2, w**2 + d**2])
    body_kg = chassis + rest
    body_com = rest * rest_pos / body_kg
    r3 = lambda p: np.array([p[0], 0.0, p[1]])  # noqa: E731
    body_inertia = box + _parallel(chassis, -r3(body_com)) + _parallel(rest, r3(rest_pos) - r3(body_com))
    robot_com = (body_kg * body_com + sum(legs[n]["mass_kg"] * np.array(legs[n]["com_m"]) for n in LEG_NAMES)) / total
    return {
        "total_kg": total, "chassis_kg": chassis, "rest_kg": rest,
        "rest_pos_m": (float(rest_pos[0]), float(rest_pos[1])),
        "body": {"mass_kg": body_kg, "com_m": (float(body_com[0]), float(body_com[1])), "inertia": body_inertia},
        "legs": legs,
        "robot_com_m": (float(robot_com[0]), float(robot_com[1])),
        "rest_inside_body": bool(abs(rest_pos[0]) <= w / 2 and abs(rest_pos[1]) <= h / 2),
    }


def _f(v: float) -> str:
    v = float(v)
    if v == 0.0:
        v = 0.0   # no "-0"
    return f"{v:.9g}"


def _vec(*vs) -> str:
    return " ".join(_f(v) for v in vs)


def _fullinertia(t) -> str:
    return _vec(t[0, 0], t[1, 1], t[2, 2], t[0, 1], t[0, 2], t[1, 2])


def _armature(model) -> float:
    # Imported here: device pulls in the native build helpers, which the
    # XML does not need unless a model is built.
    from w2r.hil.device import plant_params
    p = plant_params(model)
    motors = float(model.robot.get("motors_per_leg", 1))
    # reflected rotor inertia: J_rotor x N^2 per motor, motors in parallel
    return p["rotor_inertia_kgm2"] * p["gear_ratio"] ** 2 * motors


def _capsules(model, leg):
    """Capsule chain of one leg in the leg's frame (origin at its joint), m."""
    import numpy as np
    from w2r.codegen.design.profile import leg_points
    g = model.geometry
    pts = leg_points(g, leg, 0.0, CAPSULES_PER_LEG + 1, inset_mm=CAPSULE_RADIUS_MM) / 1000.0
    joint = np.array([g.y_L if leg == "front" else -g.y_L, g.z_L]) / 1000.0
    return pts - joint, joint


def build_mjcf(model, world: World = World()):
    """(xml text, meta dict) of the spec's robot in `world`."""
    if model.geometry is None:
        raise ValueError(f"{model.path}: the physics twin needs the spec's geometry: section (body, joints, leg profile)")
    world.check()
    fig = twin_figures(model)
    tc = fig["contact_timeconst_s"]
    if world.timestep_s > tc / 2:
        raise ValueError(f"physics time step {world.timestep_s:g} s must be at most half the contact time "
                         f"constant twin.contact_timeconst_s = {tc:g} s")
    import xml.etree.ElementTree as ET

    import numpy as np

    from w2r.codegen.design.profile import leg_points
    g = model.geometry
    layout = mass_layout(model)
    armature = _armature(model)
    radius = CAPSULE_RADIUS_MM / 1000.0
    w, h, d = g.body_width_mm / 1000.0, g.body_height_mm / 1000.0, BODY_DEPTH_MM / 1000.0

    chains = {leg: _capsules(model, leg) for leg in LEG_NAMES}
    lowest = min(-h / 2, *(float((pts[:, 1] + joint[1]).min()) - radius for pts, joint in chains.values()))
    init_z = -lowest

    slope = math.radians(world.slope_deg)
    gravity = (-GRAVITY * math.sin(slope) + 0.0, 0.0, -GRAVITY * math.cos(slope))  # + 0.0: no -0
    solref, solimp = _vec(tc, fig["contact_dampratio"]), _vec(*SOLIMP)

    root = ET.Element("mujoco", model="walk2roll-twin")
    root.append(ET.Comment(f" generated by w2r.hil.twin.mjcf from {model.path}; see that module for the "
                           "frames and hil/README.md for every parameter's source "))
    ET.SubElement(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true")
    option = ET.SubElement(root, "option", timestep=_f(world.timestep_s), integrator="implicitfast",
                           gravity=_vec(*gravity))
    ET.SubElement(option, "flag", island="disable")
    default = ET.SubElement(root, "default")
    # No geom collides by type and affinity: the contact pairs below list
    # every pair that can touch (module docstring).
    ET.SubElement(default, "geom", condim="3", solref=solref, solimp=solimp, contype="0", conaffinity="0")
    ET.SubElement(default, "joint", damping="0")

    wb = ET.SubElement(root, "worldbody")
    grounds = ["floor"]
    ET.SubElement(wb, "geom", name="floor", type="plane", size="0 0 1",
                  friction=_vec(world.friction, 0.005, 0.0001))
    if world.step_mm is not None:
        sh = world.step_mm / 1000.0
        grounds.append("step")
        ET.SubElement(wb, "geom", name="step", type="box",
                      size=_vec(STEP_LENGTH_M / 2, 0.2, sh / 2),
                      pos=_vec(world.step_x_m + STEP_LENGTH_M / 2, 0.0, sh / 2),
                      friction=_vec(world.friction, 0.005, 0.0001))

    body = ET.SubElement(wb, "body", name="body", pos="0 0 0")
    b = layout["body"]
    ET.SubElement(body, "inertial", pos=_vec(b["com_m"][0], 0.0, b["com_m"][1]), mass=_f(b["mass_kg"]),
                  fullinertia=_fullinertia(b["inertia"]))
    ET.SubElement(body, "joint", name="root_x", type="slide", axis="1 0 0")
    ET.SubElement(body, "joint", name="root_z", type="slide", axis="0 0 1")
    ET.SubElement(body, "joint", name="root_pitch", type="hinge", axis="0 -1 0")
    ET.SubElement(body, "geom", name="body_box", type="box", size=_vec(w / 2, d / 2, h / 2))
    iy, iz = model.imu.position_mm
    ET.SubElement(body, "site", name="imu", pos=_vec(iy / 1000.0, 0.0, iz / 1000.0), size="0.003")
    ET.SubElement(body, "site", name="com", pos=_vec(g.y_G / 1000.0, 0.0, g.z_G / 1000.0), size="0.002")

    ranges = {}
    for i, leg in enumerate(LEG_NAMES):
        pts, joint = chains[leg]
        info = layout["legs"][leg]
        lo, hi = (math.radians(v) for v in model.legs[i].range_deg)
        ranges[leg] = (lo, hi)
        lb = ET.SubElement(body, "body", name=f"{leg}_leg", pos=_vec(joint[0], 0.0, joint[1]))
        com = np.array(info["com_m"]) - joint
        ET.SubElement(lb, "inertial", pos=_vec(com[0], 0.0, com[1]), mass=_f(info["mass_kg"]),
                      fullinertia=_fullinertia(info["inertia"]))
        # front opens counter-clockwise seen along +y (about -y), rear mirrors it
        ET.SubElement(lb, "joint", name=f"{leg}_hinge", type="hinge",
                      axis="0 -1 0" if leg == "front" else "0 1 0",
                      range=_vec(lo, hi), armature=_f(armature), solreflimit=solref, solimplimit=solimp)
        for k in range(len(pts) - 1):
            ET.SubElement(lb, "geom", name=f"{leg}_c{k:02d}", type="capsule", size=_f(radius),
                          fromto=_vec(pts[k, 0], 0.0, pts[k, 1], pts[k + 1, 0], 0.0, pts[k + 1, 1]))
        tip = (leg_points(g, leg, 0.0, 2)[-1] / 1000.0) - joint
        ET.SubElement(lb, "site", name=f"{leg}_tip", pos=_vec(tip[0], 0.0, tip[1]), size="0.002")

    contact = ET.SubElement(root, "contact")
    # Ground against the robot only: the tips meet on the centreline when
    # closed, where the printed legs touch without a force the paper models,
    # and a leg never reaches the body it hangs on. Per robot body, all of
    # one ground geom's pairs before the next's: the order MuJoCo's midphase
    # gave its contacts. The ground's friction in both tangent directions,
    # its torsional and rolling figures (what the floor's priority gave).
    friction = _vec(world.friction, world.friction, 0.005, 0.0001, 0.0001)
    robot_geoms = [["body_box"]] + [[f"{leg}_c{k:02d}" for k in range(len(chains[leg][0]) - 1)]
                                    for leg in LEG_NAMES]
    for names in robot_geoms:
        for ground in grounds:
            for name in names:
                ET.SubElement(contact, "pair", geom1=ground, geom2=name, condim="3", friction=friction,
                              solref=solref, solimp=solimp)
    act = ET.SubElement(root, "actuator")
    for leg in LEG_NAMES:
        ET.SubElement(act, "motor", name=f"{leg}_motor", joint=f"{leg}_hinge", gear="1")
    sensor = ET.SubElement(root, "sensor")
    ET.SubElement(sensor, "accelerometer", name="imu_acc", site="imu")
    ET.SubElement(sensor, "gyro", name="imu_gyro", site="imu")
    key = ET.SubElement(root, "keyframe")
    ET.SubElement(key, "key", name="init", qpos=_vec(0.0, init_z, 0.0, 0.0, 0.0))

    ET.indent(root, space="  ")
    xml = ET.tostring(root, encoding="unicode") + "\n"
    meta = {
        "joints": {"x": "root_x", "z": "root_z", "pitch": "root_pitch",
                   "front": "front_hinge", "rear": "rear_hinge"},
        "bodies": {"body": "body", "front": "front_leg", "rear": "rear_leg"},
        "sites": {"imu": "imu", "com": "com", "front_tip": "front_tip", "rear_tip": "rear_tip"},
        "sensors": {"accelerometer": "imu_acc", "gyro": "imu_gyro"},
        "actuators": {leg: f"{leg}_motor" for leg in LEG_NAMES},
        "pitch_sign": 1,
        # body axes in the terms of imu.mounting: the pitch axis is the one
        # about which a positive rate raises theta
        "body_axes": {"forward": "+x", "up": "+z", "pitch": "-y"},
        "init_key": "init",
        "init_z_m": init_z,
        "slope": "gravity tilted by slope_deg; floor at z = 0; x along the slope, uphill +x",
        "gravity": gravity,
        "friction": world.friction,
        "timestep_s": world.timestep_s,
        "armature_kgm2": armature,
        "range_rad": ranges,
        "capsule_radius_m": radius,
        "capsules_per_leg": CAPSULES_PER_LEG,
        "mass": {"total_kg": layout["total_kg"], "body_kg": layout["body"]["mass_kg"],
                 "chassis_kg": layout["chassis_kg"], "rest_kg": layout["rest_kg"],
                 "front_leg_kg": layout["legs"]["front"]["mass_kg"], "rear_leg_kg": layout["legs"]["rear"]["mass_kg"],
                 "rest_pos_m": layout["rest_pos_m"], "robot_com_m": layout["robot_com_m"],
                 "rest_inside_body": layout["rest_inside_body"]},
        "step": None if world.step_mm is None else {"height_m": world.step_mm / 1000.0, "x_m": world.step_x_m},
    }
    return xml, meta


# -- the cache: a warm `w2r-hil run --physics` skips numpy and the build

CACHE_VERSION = b"mjcf-2"


def model_inputs(model) -> tuple:
    """Every part of a spec model that build_mjcf reads (directly or
    through plant_params): the cache key's share of the spec. All plain
    values (dataclasses of floats, tuples, strings, dicts in the spec's
    order), so their repr is exact and the same in every process."""
    return (model.path, model.geometry, model.robot, model.plant, model.imu,
            tuple(model.legs), getattr(model, "twin", {}))


def _source_digest():
    """The code behind build_mjcf's output: this module, device.py
    (plant_params), the generator's files (the leg evaluator,
    codegen/design/profile.py, among them), numpy's and Python's versions."""
    import hashlib
    import importlib.util
    import sys
    from pathlib import Path

    from w2r.hil import build as hilbuild
    h = hashlib.sha256(CACHE_VERSION + b"\0" + sys.version.encode() + b"\0")
    here = Path(__file__).resolve()
    for path in (here, here.parent.parent / "device.py"):
        h.update(path.read_bytes() + b"\0")
    h.update(hilbuild._codegen_digest().encode() + b"\0")
    spec = importlib.util.find_spec("numpy")
    if spec is not None and spec.submodule_search_locations:
        version = Path(list(spec.submodule_search_locations)[0]) / "version.py"
        h.update(version.read_bytes() if version.is_file() else b"?")
    return h.hexdigest()


def cache_key(model, world: World) -> str:
    """The entry of build_mjcf(model, world): the code behind it, the
    model's inputs (a hil.specview.SpecView by its own key, which covers
    everything the model is made from) and the world."""
    import hashlib

    from w2r.hil.specview import SpecView
    h = hashlib.sha256(_source_digest().encode() + b"\0")
    part = "view " + model.key if isinstance(model, SpecView) else repr(model_inputs(model))
    h.update(part.encode() + b"\0" + repr(world).encode())
    return h.hexdigest()[:24]


def cache_dir():
    """$W2R_MJCF_CACHE, else mjcf/ in the HIL's build cache."""
    import os
    from pathlib import Path

    from w2r.hil import build as hilbuild
    env = os.environ.get("W2R_MJCF_CACHE")
    return Path(env) if env else hilbuild.cache_root() / "mjcf"


def _plain(v):
    """v with numpy's scalars (float subclasses) as builtin numbers, so
    marshal stores it."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return type(v)(_plain(x) for x in v)
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return v
    if isinstance(v, int):
        return int(v)
    if isinstance(v, float):
        return float(v)
    return v


def cached_mjcf(model, world: World = World()):
    """build_mjcf(model, world), kept in the per-user build cache
    (~/.cache/w2r/hil/mjcf/) under a key of everything it depends on
    (cache_key): the same text and meta, without importing numpy or
    evaluating the legs again. model: a w2r.codegen model or its
    hil.specview.SpecView. World errors are raised as build_mjcf raises
    them; a cache that cannot be read or written costs a build. Stored
    with marshal (builtins only): reading it imports nothing."""
    import marshal

    from w2r.hil import build as hilbuild
    from w2r.hil.specview import SpecView, full_model
    if (not model.has_geometry) if isinstance(model, SpecView) else model.geometry is None:
        return build_mjcf(full_model(model), world)  # its error
    world.check()
    path = cache_dir() / (cache_key(model, world) + ".marshal")
    try:
        with open(path, "rb") as f:
            xml, meta = marshal.load(f)
        if isinstance(xml, str) and isinstance(meta, dict):
            return xml, meta
    except (OSError, EOFError, ValueError, TypeError):
        pass
    xml, meta = build_mjcf(full_model(model), world)
    try:
        blob = marshal.dumps((xml, _plain(meta)))
    except ValueError:
        return xml, meta   # a value marshal cannot store: no entry, still correct
    hilbuild.write_cache_file(path, blob)
    return xml, meta
