"""The hidden-value logs docs/twin.md's fit section is measured on: the
twin itself as a robot with known values, its log as a monitor writes it
(the ground-truth columns cut, 5 % of rows dropped, a 0.3 s reconnect's
gap, a device restart before it), and the truth's own residual against it
in the fitting twin (w2r.hil.studies.fit.trial_task), so a mismatch
between the twin that made the log and the twin that fits it shows as a
truth that does not reproduce its own log.

    python bench/fit_hidden.py make OUTDIR            # robot1.yaml, robot2.yaml, their logs and held-out runs
    python bench/fit_hidden.py truth OUTDIR ROBOT     # the truth's residual per stage, at the log's settings
    python bench/fit_hidden.py predict OUTDIR ROBOT FITTED.yaml [N]   # held-out time per revolution, fitted band

Then `w2r-design fit OUTDIR/robotN.csv --gait gait.yaml -o fitted.yaml`."""
from __future__ import annotations

import os
import random
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SPEC = os.path.join(ROOT, "gait.yaml")
BIN = os.path.join(ROOT, ".venv", "bin")

# the spec's lines each value is written on (gait.yaml), and the two robots
LINES = {"plant.stall_torque_nm": "  stall_torque_nm: {}", "plant.no_load_rpm": "  no_load_rpm: {}",
         "plant.friction_nm": "  friction_nm: {}", "plant.rotor_inertia_kgm2": "  rotor_inertia_kgm2: {}",
         "twin.floor_friction": "  floor_friction: {}"}
SPEC_VALUES = {"plant.stall_torque_nm": "0.35", "plant.no_load_rpm": "60", "plant.friction_nm": "0.02",
               "plant.rotor_inertia_kgm2": "9.0e-9", "twin.floor_friction": "0.5"}
ROBOTS = {
    "robot1": {"plant.stall_torque_nm": 0.28, "plant.no_load_rpm": 50, "plant.friction_nm": 0.03,
               "plant.rotor_inertia_kgm2": "9.0e-9", "geometry.com_mm.y": 3, "geometry.com_mm.z": 2,
               "twin.floor_friction": 0.5},
    "robot2": {"plant.stall_torque_nm": 0.25, "plant.no_load_rpm": 45, "plant.friction_nm": 0.015,
               "plant.rotor_inertia_kgm2": "1.5e-8", "geometry.com_mm.y": 5, "geometry.com_mm.z": 4,
               "twin.floor_friction": 0.4},
}
LOG_SEED, IMU_NOISE, LOG_S = 5, 2, 4        # the log's IMU noise seed and scale (datasheet multiples), length
HELD_OUT_SEED, HELD_OUT_S = 9, 10
MONITOR_COLUMNS_END = "world_x_m"           # the twin's ground truth starts here


def robot_spec(values):
    text = open(SPEC, encoding="utf-8").read()
    for k, line in LINES.items():
        old = line.format(SPEC_VALUES[k])
        assert text.count(old) == 1, old
        text = text.replace(old, line.format(values[k]))
    old = "com_mm: {y: 4, z: 3}"
    assert text.count(old) == 1
    return text.replace(old, f"com_mm: {{y: {values['geometry.com_mm.y']:g}, z: {values['geometry.com_mm.z']:g}}}")


def monitor_log(raw, out, seed=3):
    """As tests/test_twin_fit.py's _monitor_log: the twin's CSV as a robot's monitor writes it."""
    lines = open(raw, encoding="utf-8").read().splitlines()
    comments = [x for x in lines if x.startswith("#")]
    rows = [x.split(",") for x in lines if not x.startswith("#")]
    head = rows[0][:rows[0].index(MONITOR_COLUMNS_END)]
    body = [r[:len(head)] for r in rows[1:]]
    r = random.Random(seed)
    kept = [b for b in body if float(b[0]) <= 0.5]
    for b in body:
        t = float(b[0])
        if 1.5 <= t < 1.8 or r.random() < 0.05:
            continue
        kept.append(b)
    with open(out, "w", encoding="utf-8") as fh:
        fh.write("\n".join(comments + [",".join(head)] + [",".join(b) for b in kept]) + "\n")


def make(outdir):
    os.makedirs(outdir, exist_ok=True)
    for name, values in ROBOTS.items():
        spec = os.path.join(outdir, name + ".yaml")
        with open(spec, "w", encoding="utf-8") as fh:
            fh.write(robot_spec(values))
        raw = os.path.join(outdir, name + "-raw.csv")
        subprocess.run([os.path.join(BIN, "w2r-hil"), "run", "--physics", "--gait", spec, "--mode", "roll@0.1",
                        "--duration", str(LOG_S), "--seed", str(LOG_SEED), "--imu-noise", str(IMU_NOISE),
                        "--csv", raw, "--quiet"], check=True)
        monitor_log(raw, os.path.join(outdir, name + ".csv"))
        r = subprocess.run([os.path.join(BIN, "w2r-hil"), "run", "--physics", "--gait", spec, "--mode", "roll@0.1",
                            "--duration", str(HELD_OUT_S), "--seed", str(HELD_OUT_SEED),
                            "--csv", os.path.join(outdir, name + "-held-out.csv")],
                           check=True, capture_output=True, text=True)
        print(name, "held out:", next((x for x in r.stdout.splitlines() if "revolutions" in x), r.stdout[-200:]))


def truth(outdir, name, noise_scale=None):
    """The truth's residual in the fitting twin, stage by stage."""
    from w2r.hil.studies import fit
    from w2r.host import spec as hostspec
    layout, model = hostspec.load(SPEC)
    ref = fit.reference(os.path.join(outdir, name + ".csv"), model, layout)
    from w2r.hil.studies.ensemble import spec_bundle
    spec = spec_bundle(SPEC)
    from w2r.hil import build
    build.build("normal", spec=SPEC, model=model)
    values = {k: float(v) for k, v in ROBOTS[name].items()}
    stages = fit.plan_stages(spec, model, ref, list((k, (0, 1)) for k in values), 480, 1, None, 0.001)
    for st in stages:
        dims = [k for k, _ in st["dims"]]
        for seed in (1, 5):
            plan = {"ref": st["ref"], "noise_seed": seed, "timestep_s": 0.001}
            if noise_scale is not None:
                plan["noise_scale"] = noise_scale
            r = fit.trial_task(spec, {k: values[k] for k in dims} if len(dims) < len(values) else values,
                               {**plan, "fixed": values})
            res = r["residual"]
            print(f"{name} {st['what'][:40]}... noise seed {seed}: {res['total']:.3f} deg "
                  + " ".join(f"{c} {res[c]:.3f}" for c in st["ref"].get("channels", fit.CHANNELS))
                  + f", events matched {res['matched']}, shift {res['shift_s'] * 1000:.1f} ms")


def _yaml_num(v):
    t = repr(float(v))
    return t.replace("e", ".0e", 1) if "e" in t and "." not in t else t     # YAML reads 9e-09 as text


def _with(text, values):
    """The spec text with these values where fitted.yaml writes them."""
    import re
    for k, v in values.items():
        if k.startswith("geometry.com_mm."):
            axis = k[-1]
            text, n = re.subn(r"(com_mm: \{[^}]*\b" + axis + r": )[^,}]+", lambda m: m.group(1) + _yaml_num(v), text, count=1)
        else:
            text, n = re.subn(r"^(  " + k.split(".")[1] + r": ).*$", lambda m: m.group(1) + _yaml_num(v), text, count=1,
                              flags=re.M)
        assert n == 1, k
    return text


def _s_per_rev(spec, csv):
    import re
    r = subprocess.run([os.path.join(BIN, "w2r-hil"), "run", "--physics", "--gait", spec, "--mode", "roll@0.1",
                        "--duration", str(HELD_OUT_S), "--seed", str(HELD_OUT_SEED), "--csv", csv],
                       check=True, capture_output=True, text=True)
    m = re.search(r"revolutions \(([\d.]+) s each\)", r.stdout)
    return float(m.group(1)) if m else None


def predict(outdir, name, fitted, n=8):
    """The held-out run (another noise seed, 10 s) of the robot, of the
    fitted twin, and of n draws from the fitted intervals (seeded, uniform
    on each interval's own scale, the rest of fitted.yaml as written): the
    fitted twin's prediction as a band over its stated uncertainty."""
    from w2r.codegen import load_spec
    from w2r.hil.studies import fit
    model = load_spec(fitted)
    text = open(fitted, encoding="utf-8").read()
    iv = {k: e["estimate"] for k, e in model.parameters if k in ROBOTS[name]}
    truth = _s_per_rev(os.path.join(outdir, name + ".yaml"), os.path.join(outdir, "predict.csv"))
    preds = [_s_per_rev(fitted, os.path.join(outdir, "predict.csv"))]
    rnd = random.Random(1)
    for j in range(n):
        vals = {k: fit._from_unit(k, rnd.random(), lo, hi) for k, (lo, hi) in iv.items()}
        spec = os.path.join(outdir, f"predict-{j}.yaml")
        with open(spec, "w", encoding="utf-8") as fh:
            fh.write(_with(text, vals))
        preds.append(_s_per_rev(spec, os.path.join(outdir, "predict.csv")))
    got = sorted(p for p in preds if p is not None)
    med = got[len(got) // 2] if got else None
    print(f"{name}: robot {truth} s per revolution; fitted {preds[0]}; the fitted and {n} draws from the intervals: "
          f"{['-' if p is None else p for p in preds]} (None: did not roll on); median {med}"
          + (f" ({100 * (med - truth) / truth:+.1f} %)" if med and truth else ""))


if __name__ == "__main__":
    if sys.argv[1] == "make":
        make(sys.argv[2])
    elif sys.argv[1] == "truth":
        truth(sys.argv[2], sys.argv[3], float(sys.argv[4]) if len(sys.argv) > 4 else None)
    elif sys.argv[1] == "predict":
        predict(sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]) if len(sys.argv) > 5 else 8)
