"""Issue 22 in the field: parameters that survive a power cycle (the EEPROM's
two slots, a power cut at every byte of a save), jog, and `w2r-host bringup`
naming each wiring fault of the stand (`w2r-hil serve --wiring`) with its
fix, and passing a correct robot.

The power-cut sweep runs the firmware in this process (the HIL's EEPROM and
supply, hil/native/hil_eeprom.cpp); everything else goes through the real
CLIs on the emulated serial device."""
import os
import struct
import subprocess
import sys
import threading

import pytest

from test_host_helpers import ROOT, SPEC, Terminal, cli, run, wait_for
from w2r.hil.pytest_plugin import hil_serve  # noqa: F401  (fixture)

SPEED = 2


# -- the power cut at every byte of a save (in process) ----------------------

class Robot:
    """The firmware on the stand, driven frame by frame in virtual time."""

    def __init__(self):
        from w2r.hil.session import Emulator, load_model
        from w2r.hil.stand import Hands
        from w2r.host.framing import Encoder, FrameDecoder
        model, path = load_model(None)
        self.emu = Emulator(Hands(os.devnull + ".absent", model.imu).recording(3600.0), model, path)
        self.layout = self.emu.layout
        self.enc = Encoder(self.layout)
        self.dec = FrameDecoder(self.layout, directions=("device",))
        self.t_us = 0
        self.emu.setup()

    def run(self, ms):
        from w2r.host.framing import unpack
        out = []
        for _ in range(ms):
            self.t_us += 1000
            data = self.emu.advance(self.t_us)
            if data:
                out += [(f.name, unpack(f, self.layout)) for f in self.dec.feed(data)]
        return out

    def send(self, name, *args):
        self.emu.send(self.enc.encode(name, *args))

    def param(self, pid):
        self.send("get_param", pid)
        return next(v["value"] for n, v in self.run(20) if n == "param" and v["param"] == pid)


def test_a_power_cut_at_any_byte_of_a_save_leaves_the_old_set_or_the_new_one():
    r = Robot()
    params = r.layout["params"]
    first, last = params[0], params[-1]       # the two ends of the saved image
    sources = [n for n, _ in r.layout["param_sources"]]

    va = first["min"] + (first["max"] - first["min"]) * 0.25
    vb = first["min"] + (first["max"] - first["min"]) * 0.75

    def save(a, cut=None):
        r.send("set_param", first["id"], a)
        r.send("set_param", last["id"], _last(last, a, va))
        r.run(20)
        if cut is not None:
            r.emu.dev.cut_power_after(cut)
        r.send("save_params")
        return r.run(200)

    frames = save(va)
    assert ("stored", {"status": 0, "seq": 1, "slot": 0}) in frames
    image_bytes, _ = r.emu.dev.eeprom_writes()
    assert image_bytes == 7 + 4 * len(params) + 2      # seq, hash, count, the values, CRC
    old = va
    outcomes = []
    for n in range(1, image_bytes + 1):
        new = vb if old == va else va
        before = r.emu.dev.power_cycles()
        frames = save(new, cut=n)
        assert r.emu.dev.power_cycles() == before + 1, n
        ident = next(v for name, v in frames if name == "identify")
        got, got_last = r.param(first["id"]), r.param(last["id"])
        # Both ends of the image from the same save: never a mix.
        assert (got == pytest.approx(old) and got_last == pytest.approx(_last(last, old, va))) or \
               (got == pytest.approx(new) and got_last == pytest.approx(_last(last, new, va))), n
        assert sources[ident["params"]] == "eeprom", n
        outcomes.append("new" if got == pytest.approx(new) else "old")
        old = got
        # A clean save of the other value: the next cut starts from a known set.
        other = vb if old == va else va
        assert any(name == "stored" and v["status"] == 0 for name, v in save(other)), n
        old = other
    # Only the cut after the image's last byte (its CRC's high byte) lands the new set.
    assert outcomes == ["old"] * (image_bytes - 1) + ["new"]


def _last(last, value, va):
    return last["min"] + (last["max"] - last["min"]) * (0.25 if value == va else 0.75)


# -- through the CLI: save, power cycle, reset-params, another spec's set ------

def _serve(hil_serve, tmp_path, *extra, name="tty"):
    link = str(tmp_path / name)
    hand = tmp_path / "hand.txt"
    if not hand.exists():
        hand.write_text("upright\n")
    dev = hil_serve(None, speed=SPEED, link=link, hand=hand, extra=extra)
    wait_for(lambda: run("get", link, "pid.front.kp", "--spec", SPEC).returncode == 0, timeout=60,
             what="the device answering")
    return dev, link


def _identify(link):
    r = run("monitor", link, "--spec", SPEC, "--plain", "--duration", "1")
    # up to the WiFi state (issue 23), which comes last
    return next(ln for ln in r.stdout.splitlines() if ln.startswith("identify ")).split(" wifi=")[0]


@pytest.mark.slow
def test_save_survives_a_power_cycle_and_reset_params_goes_back_to_the_spec(hil_serve, tmp_path):
    eeprom = tmp_path / "eeprom.bin"
    dev, link = _serve(hil_serve, tmp_path, "--eeprom", eeprom)
    assert _identify(link).endswith(" params=spec")
    assert run("set", link, "pid.front.kp", "0.21", "--spec", SPEC).returncode == 0
    saved = run("save", link, "--spec", SPEC)
    assert saved.returncode == 0, saved.stderr
    assert saved.stdout.startswith("saved 24 parameters in EEPROM slot 0 (set #1, spec hash 0x")
    assert dev.stop() == 0
    assert eeprom.stat().st_size == 256
    # power on again: the saved set is in force
    dev, link = _serve(hil_serve, tmp_path, "--eeprom", eeprom, name="tty2")
    assert run("get", link, "pid.front.kp", "--spec", SPEC).stdout == "pid.front.kp = 0.21 1/deg\n"
    assert _identify(link).endswith(" params=eeprom")
    back = run("reset-params", link, "--spec", SPEC)
    assert back.returncode == 0, back.stderr
    assert "back to the spec's values and saved: 24 parameters in EEPROM slot 1 (set #2," in back.stdout
    assert run("get", link, "pid.front.kp", "--spec", SPEC).stdout == "pid.front.kp = 0.16 1/deg\n"
    assert dev.stop() == 0
    # a set saved by firmware of another spec (its hash changed, CRC valid) is ignored, and said so
    image = bytearray(eeprom.read_bytes())
    for base in (0, 128):
        image[base + 2:base + 6] = struct.pack("<I", 0x12345678)
        n = 7 + 4 * image[base + 6]
        from w2r.host.framing import crc16
        image[base + n:base + n + 2] = struct.pack("<H", crc16(bytes(image[base:base + n])))
    eeprom.write_bytes(bytes(image))
    dev, link = _serve(hil_serve, tmp_path, "--eeprom", eeprom, name="tty3")
    assert _identify(link).endswith(" params=other_spec")
    assert run("get", link, "pid.front.kp", "--spec", SPEC).stdout == "pid.front.kp = 0.16 1/deg\n"


def test_eeprom_image_of_the_wrong_size_is_refused(tmp_path):
    bad = tmp_path / "e.bin"
    bad.write_bytes(b"\0" * 100)
    r = subprocess.run([sys.executable, "-m", "w2r.hil.cli", "serve", "--hand", str(tmp_path / "h"), "--eeprom",
                        str(bad)], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == (f"w2r-hil: --eeprom {bad}: 100 bytes, but the ATmega4809's EEPROM is 256 (not an image "
                        f"this command wrote)\n")


@pytest.mark.slow
def test_jog_moves_a_leg_inside_its_range_and_the_firmware_refuses_outside(hil_serve, tmp_path):
    _, link = _serve(hil_serve, tmp_path)
    r = run("jog", link, "front", "-10", "--spec", SPEC)
    assert r.returncode == 0, r.stderr
    words = r.stdout.split()
    target, at = float(words[5]), float(words[9])
    assert r.stdout.startswith("jog front -10 deg: target ") and abs(at - target) <= 1.0
    far = run("jog", link, "front", "+30", "--spec", SPEC)
    assert far.returncode == 1 and far.stdout == ""
    assert far.stderr == (f"w2r-host jog: the device on {link} refused jog front +30: {target:.1f} +30 = "
                          f"{target + 30:.1f} deg is outside legs.front.range_deg [-10, 45]\n")
    # the target did not move
    again = run("jog", link, "front", "+5", "--spec", SPEC)
    assert again.returncode == 0 and f"target {target + 5:.1f} deg" in again.stdout


# -- bring-up on the stand ----------------------------------------------------

POSE_OF = (("upright", "upright"), ("forward", "forward"), ("back", "back"), ("upside down", "upside-down"))


def bringup(link, hand, opens):
    """`w2r-host bringup` with a test playing the owner: it answers whether
    each leg swung open (opens[leg], what the owner sees) and moves the body
    (the --hand file) to each pose bring-up asks for."""
    p = subprocess.Popen(cli("bringup", link, "--spec", SPEC), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, bufsize=1, cwd=ROOT)
    out = []
    timer = threading.Timer(240, p.kill)
    timer.start()
    try:
        for line in p.stdout:
            out.append(line)
            if line.startswith("? "):
                leg = "front" if "front leg" in line else "rear"
                p.stdin.write(("y" if opens[leg] else "n") + "\n")
                p.stdin.flush()
            elif line.startswith("> "):
                pose = next(v for k, v in POSE_OF if k in line.split("(")[0].lower())
                hand.write_text(pose + "\n")
        p.wait()
    finally:
        timer.cancel()
    return p.returncode, "".join(out), p.stderr.read()


@pytest.mark.slow
def test_bringup_names_three_wiring_faults_and_their_fixes(hil_serve, tmp_path):
    _, link = _serve(hil_serve, tmp_path, "--bod", "4.3v", "--wiring",
                     "front-motor-reversed,rear-encoder-swapped,imu-rotated-180")
    # the owner sees the front leg close when bring-up opens it (its motor runs backward); the rear opens
    rc, out, err = bringup(link, tmp_path / "hand.txt", {"front": False, "rear": True})
    assert rc == 1, (out, err)
    report = out.split("bring-up found 3 problems to fix:\n", 1)[1].splitlines()
    assert report == [
        f"  1. the front motor turns the wrong way: swap its two leads at the driver, or swap legs.front.in1_pin "
        f"and in2_pin in {SPEC}:39 (5 <-> 4)",
        f"  2. the rear encoder counts backward: swap its A and B lines, or swap legs.rear.enc_a_pin and enc_b_pin "
        f"in {SPEC}:57 (13 <-> 12)",
        f"  3. the IMU board is mounted turned half a turn about the vertical (upright reads +0.0 deg, tipping "
        f"forward raises theta_G): turn the board back, or set imu.mounting.forward: -y and imu.mounting.pitch: -x "
        f"in {SPEC}:74"]
    assert "skipped: homing with the legs miswired would drive them into their stops" in out


@pytest.mark.slow
def test_bringup_names_swapped_legs_a_dead_encoder_a_fighting_pair_and_an_upside_down_board(hil_serve, tmp_path):
    _, link = _serve(hil_serve, tmp_path, "--bod", "4.3v", "--wiring", "legs-swapped")
    rc, out, err = bringup(link, tmp_path / "hand.txt", {"front": True, "rear": True})
    assert rc == 1, (out, err)
    assert out.endswith(
        "bring-up found 1 problem to fix:\n  1. a pulse of one leg moved the other: the two motor connectors are "
        "swapped between the driver's channels; swap them back, or swap the legs' pins in "
        f"{SPEC}:39 (legs.front in1/in2/pwm_pin 5/4/3 <-> legs.rear 7/8/9)\n")
    (tmp_path / "b").mkdir()
    _, link = _serve(hil_serve, tmp_path / "b", "--bod", "4.3v", "--wiring", "front-encoder-dead,imu-upside-down")
    rc, out, err = bringup(link, tmp_path / "b" / "hand.txt", {"front": True, "rear": True})
    assert rc == 1, (out, err)
    report = out.split("bring-up found 2 problems to fix:\n", 1)[1].splitlines()
    assert report[0] == ("  1. the front encoder's count did not change while its leg moved: plug the front encoder "
                         "in (lines A on pin 10, B on pin 11)")
    assert report[1] == (f"  2. the IMU board is mounted upside down (upright reads +180.0 deg, tipping forward "
                         f"raises theta_G): turn the board back, or set imu.mounting.up: -z and imu.mounting.pitch: "
                         f"-x in {SPEC}:75")
    # a leg that does not move: the owner says so, and with two motors per leg the pair is fighting
    (tmp_path / "c").mkdir()
    _, link = _serve(hil_serve, tmp_path / "c", "--bod", "4.3v", "--wiring", "rear-motor-pair-fighting")
    rc, out, err = bringup(link, tmp_path / "c" / "hand.txt", {"front": True, "rear": False})
    assert rc == 1, (out, err)
    assert out.endswith(
        "bring-up found 1 problem to fix:\n  1. the rear leg did not move when pulsed either way: one motor of its "
        "pair is wired reversed and fights the other (swap that motor's two leads), or both are unplugged, or the "
        "driver's standby pin 6 is not wired\n")


@pytest.mark.slow
def test_bringup_passes_a_correct_robot_with_nothing_to_fix(hil_serve, tmp_path):
    _, link = _serve(hil_serve, tmp_path, "--bod", "4.3v")
    rc, out, err = bringup(link, tmp_path / "hand.txt", {"front": True, "rear": True})
    assert rc == 0, (out, err)
    assert "PROBLEM" not in out
    for text in ("ok: reset cause power_on, brown-out detection 4.3V", "ok: front leg: motor and encoder turn the "
                 "expected way", "ok: homing found both stops", "ok: front leg: range -10.0 .. 4",
                 "ok: IMU: upright +0.0, forward -45.0, back +45"):
        assert text in out, (text, out)
    assert out.splitlines()[-1].startswith("bring-up: ") and out.endswith(" checks passed, nothing to fix\n")


@pytest.mark.slow
def test_jog_and_save_go_through_a_running_monitor_and_its_command_line(hil_serve, tmp_path):
    _, link = _serve(hil_serve, tmp_path, "--eeprom", tmp_path / "e.bin")
    term = Terminal(["monitor", link, "--spec", SPEC, "--duration", "300"])
    try:
        term.wait(": command", timeout=120)
        # the port is the monitor's: jog and save from another process go through it
        r = run("jog", link, "rear", "-12", "--spec", SPEC)
        assert r.returncode == 0 and r.stdout.startswith("jog rear -12 deg: target "), r.stderr
        term.wait("jog rear -12")
        s = run("save", link, "--spec", SPEC)
        assert s.returncode == 0 and s.stdout.startswith("saved 24 parameters in EEPROM slot 0"), s.stderr
        # and from its own command line
        term.send(":jog front -8\r")
        term.wait("jog front -8: ok")
        term.send(":jog front +90\r")
        term.wait("jog front +90: out_of_range")    # the firmware refusing a jog past the range
        assert term.quit() == 0
    finally:
        term.close()
