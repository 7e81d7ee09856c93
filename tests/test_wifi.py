"""The robot over WiFi (issue 23): the firmware in the HIL behind the NINA-W102
model, reached by the real `w2r-host` as udp://127.0.0.1:PORT.

Assertions use the logs and the counters the robot reports, never wall time.
"""
import os
import socket
import subprocess
import time

import pytest

from test_host_helpers import ROOT, SPEC, Background, read_csv, run, summary
from w2r.host import wifi
from w2r.host.framing import Encoder
from w2r.codegen import load_spec
from w2r.codegen.protocol import layout_dict

from w2r.hil.pytest_plugin import hil_serve  # noqa: E402,F401  (fixture)

REC = os.path.join(ROOT, "hil", "recordings")
LAYOUT = layout_dict(load_spec(SPEC))
MAC_SRC = os.path.join(ROOT, "firmware", "lib", "w2r_core", "src")


def test_chaskey_of_the_firmware_and_of_the_host_agree(tmp_path):
    """One MAC on two sides: the firmware's C++ (compiled natively) and
    host/wifi.py give the same tags for every length across block edges."""
    main = tmp_path / "mac.cpp"
    main.write_text(
        '#include <stdio.h>\n#include "w2r_mac.h"\n'
        "int main() { uint8_t k[16], m[64], t[8];\n"
        "  for (int i = 0; i < 16; ++i) k[i] = (uint8_t)(i * 11 + 3);\n"
        "  for (int i = 0; i < 64; ++i) m[i] = (uint8_t)(i * 7 + 1);\n"
        "  w2r::Chaskey c; c.set_key(k);\n"
        "  for (int n = 0; n <= 64; ++n) {\n    c.mac(m, (uint8_t)n, t);\n"
        '    for (int i = 0; i < 8; ++i) printf("%02x", t[i]);\n    printf("\\n");\n  }\n}\n')
    exe = tmp_path / "mac"
    subprocess.run(["g++", "-O1", "-Wall", "-Wextra", "-Werror", "-I", MAC_SRC, str(main),
                    os.path.join(MAC_SRC, "w2r_mac.cpp"), "-o", str(exe)], check=True)
    native = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
    key = bytes((i * 11 + 3) & 0xFF for i in range(16))
    msg = bytes((i * 7 + 1) & 0xFF for i in range(64))
    assert native == [wifi.chaskey(key, msg[:n]).hex() for n in range(65)]
    # a tag depends on every byte and on the key
    assert len(set(native)) == 65
    assert wifi.chaskey(key, msg[:20]) != wifi.chaskey(bytes(16), msg[:20])


def _serve_wifi(hil_serve, tmp_path, recording="upright.csv", extra=(), name="tty", device=False):
    link = str(tmp_path / name)
    dev = hil_serve(os.path.join(REC, recording), speed=1, loop=True, link=link,
                    extra=("--wifi", "127.0.0.1:0") + tuple(extra))
    # a hang guard, not a timing bound: the first serve may build the firmware
    line = dev.wait_line("wifi: ", timeout=300)
    assert line is not None, "no wifi line from w2r-hil serve: %r" % dev.stdout_lines
    assert line.startswith("wifi: udp://127.0.0.1:"), line
    if device:
        return link, line.split(": ", 1)[1], dev
    return link, line.split(": ", 1)[1]


def _rtt(line):
    """(median ms, max ms, n) of the wifi link line's RTT."""
    import re
    m = re.search(r"RTT median ([0-9.]+) ms, max ([0-9.]+) ms \(n ([0-9]+)\)", line)
    assert m, line
    med, top, n = float(m.group(1)), float(m.group(2)), int(m.group(3))
    assert 0 < med <= top, line
    return med, top, n


@pytest.mark.slow
def test_the_owner_s_monitor_measures_the_round_trip_of_its_commands(hil_serve, tmp_path):
    """With the key, every heartbeat (one a second: the spec has no link
    timeout) and the identify_req are commands the robot acks: the link line
    has their round trip's median and max."""
    _link, url = _serve_wifi(hil_serve, tmp_path)
    owner = tmp_path / "owner"
    owner.mkdir()
    (owner / "secrets.yaml").write_text("wifi_key: '%s'\n" % wifi.TWIN_KEY.hex())
    r = run("monitor", url, "--spec", SPEC, "--plain", "--duration", "3.5", cwd=str(owner), timeout=120)
    assert r.returncode == 0, r.stderr
    line = next(x for x in r.stderr.splitlines() if x.startswith("wifi link: "))
    assert _rtt(line)[2] >= 3, line
    assert "refused by the robot: 0 bad tag, 0 replayed" in line
    assert wifi.TWIN_KEY.hex() not in r.stdout + r.stderr


def _rows(path):
    header, rows = read_csv(path)
    return [tuple(r) for r in rows], header


@pytest.mark.slow
def test_monitor_over_udp_logs_the_rows_the_serial_log_has(hil_serve, tmp_path):
    link, url = _serve_wifi(hil_serve, tmp_path)
    serial = Background(["monitor", link, "--spec", SPEC, "--plain", "--csv", str(tmp_path / "serial.csv"),
                         "--duration", "4"])
    r = run("monitor", url, "--spec", SPEC, "--plain", "--csv", tmp_path / "udp.csv", "--duration", "3",
            timeout=120)
    serial.communicate(timeout=120)
    assert r.returncode == 0, r.stderr
    s = summary(r.stderr)
    assert s["CRC_errors"] == 0
    # the link's own line: packets and frames per packet within the module's ~50 packets/s
    line = next(x for x in r.stderr.splitlines() if x.startswith("wifi link: "))
    assert "wifi up" in line
    fpp = float(line.split("(")[1].split(" frames per packet")[0])
    assert fpp >= 2.0, line   # 100 frames/s in <= 50 packets/s
    assert f"{s['lost']} frames lost (" in line
    # read-only: the round trip of its bare identify_reqs (the first, then a ping every 2 s)
    assert _rtt(line)[2] >= 1, line
    udp_rows, header = _rows(tmp_path / "udp.csv")
    serial_rows, serial_header = _rows(tmp_path / "serial.csv")
    assert header == serial_header
    assert len(udp_rows) >= 200
    # the same frames, field for field, wherever both logs have a row (by seq and device time)
    both = set(serial_rows) & set(udp_rows)
    key = {r[:2] for r in serial_rows}
    shared = [r for r in udp_rows if r[:2] in key]
    assert len(shared) >= 100    # the two monitors overlap by ~2 s of the robot's 100 rows/s
    assert all(r in both for r in shared)
    # loss from the sequence numbers: at most 1 % (the HIL at nominal settings)
    assert s["lost"] <= 0.01 * s["frames"], r.stderr


def test_commands_need_the_key_and_a_fresh_counter(hil_serve, tmp_path):
    link, url = _serve_wifi(hil_serve, tmp_path)
    env_dir = tmp_path / "owner"
    env_dir.mkdir()
    # another key first, while no owner has spoken (the robot answers whoever asks)
    (env_dir / "secrets.yaml").write_text("wifi_key: '%s'\n" % ("ab" * 16))
    r = run("send", url, "stop", "--spec", SPEC, cwd=str(env_dir))
    assert r.returncode == 1
    assert "refused the command: its tag does not match the robot's key" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert "ab" * 16 not in r.stderr

    # a good datagram, the same again (a replay), one under another key
    host, port = wifi.parse(url)
    enc = Encoder(LAYOUT)
    hb = enc.encode("heartbeat")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    good = wifi.seal(wifi.TWIN_KEY, 1000, hb)
    sock.sendto(good, (host, port))
    sock.sendto(good, (host, port))                               # the same datagram again: a replay
    sock.sendto(wifi.seal(bytes(16), 1001, hb), (host, port))     # another key
    refused = replays = None
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and replays != 1:
        try:
            d = sock.recv(4096)
        except socket.timeout:
            continue
        if d[0] == wifi.MAGIC:
            _, _, _, _, refused, replays, _ = wifi.HDR.unpack_from(d)
    sock.close()
    assert replays == 1
    assert refused >= 2     # the other key's run above and this datagram

    (env_dir / "secrets.yaml").write_text("wifi_key: %s\n" % wifi.TWIN_KEY.hex())
    r = run("send", url, "stop", "--spec", SPEC, cwd=str(env_dir))
    assert r.returncode == 0, r.stderr
    assert "stop: acknowledged" in r.stdout
    assert wifi.TWIN_KEY.hex() not in r.stdout + r.stderr


def test_a_bad_key_in_secrets_is_one_sentence_without_the_value(tmp_path):
    (tmp_path / "secrets.yaml").write_text("wifi_key: not-a-key-at-all\n")
    r = run("send", "udp://127.0.0.1:9", "stop", "--spec", SPEC, cwd=str(tmp_path))
    assert r.returncode == 2
    assert "wifi_key is not 32 hexadecimal digits" in r.stderr
    assert "not-a-key-at-all" not in r.stderr


def test_the_wifi_state_reaches_the_serial_monitor_and_its_csv(hil_serve, tmp_path):
    """Serial keeps working beside WiFi and reports it: the identify frame's
    wifi and rssi_dbm, the once-a-second wifi frame (--plain), the CSV's
    wifi columns on every row."""
    link, _url = _serve_wifi(hil_serve, tmp_path)
    r = run("monitor", link, "--spec", SPEC, "--plain", "--csv", tmp_path / "serial.csv", "--duration", "2.5",
            timeout=120)
    assert r.returncode == 0, r.stderr
    ident = [x for x in r.stdout.splitlines() if x.startswith("identify ")]
    assert ident and " wifi=up rssi=-52" in ident[0], ident
    wifi = [x for x in r.stdout.splitlines() if x.startswith("wifi ")]
    assert len(wifi) >= 2, r.stdout[-2000:]     # once a second
    assert all("state=up rssi=-52 " in x for x in wifi), wifi
    rows, header = _rows(tmp_path / "serial.csv")
    assert header[-2:] == ["wifi", "wifi_rssi_dbm"]
    assert len(rows) >= 150
    assert {row[-2:] for row in rows} == {("up", "-52")}


def _free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.slow
def test_ports_lists_the_robot_announcing_itself(hil_serve, tmp_path):
    """The robot broadcasts its identify once a second (the HIL delivers the
    broadcast to 127.0.0.1 at --wifi-announce); `w2r-host ports --listen`
    names it by address, robot and spec, hash and RSSI."""
    aport = _free_udp_port()
    _link, url = _serve_wifi(hil_serve, tmp_path, extra=("--wifi-announce", str(aport)))
    r = run("ports", "--listen", "2.5", "--announce-port", str(aport), timeout=60)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    at = lines.index(f"robots announcing on UDP port {aport} (2.5 s):")
    (robot,) = lines[at + 1:]
    want = "0x%08x" % LAYOUT["spec_hash"]
    assert robot.startswith(url + " "), robot
    assert "walk2roll-prototype (gait.yaml)" in robot and f"spec {want}" in robot, robot
    assert robot.endswith("wifi up  RSSI -52 dBm"), robot
    # nobody on another port: said so, exit 0
    r = run("ports", "--listen", "1.2", "--announce-port", str(_free_udp_port()), timeout=60)
    assert r.returncode == 0 and "no robot announced itself on UDP port" in r.stdout, r.stdout


def test_ports_listen_errors_are_one_sentence():
    for args, word in ((("--listen", "soon"), "'soon' is not a time in seconds"),
                       (("--announce-port", "70000"), "'70000' is not a UDP port")):
        r = run("ports", *args)
        assert r.returncode == 2 and word in r.stderr, r.stderr
        assert r.stdout == ""


def _header_until(sock, done, timeout=20):
    """The robot's datagram headers until done(header) holds (a hang guard, not a timing bound)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            d = sock.recv(4096)
        except socket.timeout:
            continue
        if d[0] == wifi.MAGIC and d[1] == wifi.KIND_BATCH:
            h = wifi.HDR.unpack_from(d)
            if done(h, d[wifi.HDR.size:]):
                return h
    raise AssertionError("no such datagram within %g s" % timeout)


def test_a_command_recorded_before_a_restart_is_refused_after_it(hil_serve, tmp_path):
    """The replay counter's mark outlives the robot: taken once, the
    datagram's counter is covered by a mark in the EEPROM (a block above
    it); after a power cycle (serve stopped and served again on the same
    --eeprom image) the same datagram is refused as a replay, and the
    owner's next command (its counter above the one the robot reports) is
    taken."""
    image = tmp_path / "eeprom.bin"
    _link, url, dev = _serve_wifi(hil_serve, tmp_path, extra=("--eeprom", str(image)), device=True)
    host, port = wifi.parse(url)
    hb = Encoder(LAYOUT).encode("heartbeat")
    recorded = wifi.seal(wifi.TWIN_KEY, 5000, hb)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    sock.sendto(recorded, (host, port))
    # taken and acted on (its ack in the stream): the mark was written first
    acked = lambda h, body: h[6] == 5000 and any(f[2] == wifi.MSG_ACK for f in wifi._frames(body))  # noqa: E731
    assert _header_until(sock, acked)[5] == 0
    mark = int.from_bytes(image.read_bytes()[112:116], "little") if image.exists() else None
    deadline = time.monotonic() + 20      # serve writes the image back within 0.1 s of wall time
    while mark != 5000 + 4096 and time.monotonic() < deadline:
        time.sleep(0.1)
        mark = int.from_bytes(image.read_bytes()[112:116], "little") if image.exists() else None
    assert mark == 5000 + 4096
    sock.close()
    assert dev.stop() == 0

    # a power cycle: the same image, served again
    _link2, url2 = _serve_wifi(hil_serve, tmp_path, extra=("--eeprom", str(image)), name="tty2")
    host, port = wifi.parse(url2)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    sock.sendto(wifi.IDENTIFY_REQ, (host, port))          # a watcher: where to send
    h = _header_until(sock, lambda h, body: True)
    assert h[6] == 5000 + 4096 and h[5] == 0              # the robot starts at its mark
    sock.sendto(recorded, (host, port))
    h = _header_until(sock, lambda h, body: h[5] >= 1)
    assert h[5] == 1 and h[4] == 0                        # refused as a replay, not for its tag
    sock.close()
    owner = tmp_path / "owner"
    owner.mkdir()
    (owner / "secrets.yaml").write_text("wifi_key: '%s'\n" % wifi.TWIN_KEY.hex())
    r = run("send", url2, "stop", "--spec", SPEC, cwd=str(owner))
    assert r.returncode == 0 and "stop: acknowledged" in r.stdout, r.stderr


def _wifi_frames(link, seconds="2.5"):
    """The states of the wifi frames a serial monitor sees in seconds."""
    r = run("monitor", link, "--spec", SPEC, "--plain", "--duration", seconds, timeout=120)
    assert r.returncode == 0, r.stderr
    return [x.split(" state=")[1].split()[0] for x in r.stdout.splitlines() if x.startswith("wifi ")]


@pytest.mark.slow
def test_network_and_key_stored_over_usb_survive_a_power_cycle(hil_serve, tmp_path, monkeypatch):
    """`w2r-host wifi PORT --ssid` / `--key` / `--forget`: through the
    generated dispatch table (serial_only: refused over WiFi), into the
    USERROW and the EEPROM, in force at once and after a power cycle (serve
    again on the same --eeprom image); forget puts the build's back."""
    monkeypatch.setenv("W2R_TEST_AP_PASS", "correct horse battery")
    owner = tmp_path / "owner"
    owner.mkdir()
    new_key = bytes(range(100, 116))
    (owner / "secrets.yaml").write_text("wifi_password: 'correct horse battery'\nwifi_key: '%s'\n" % new_key.hex())
    image = tmp_path / "eeprom.bin"
    ap = ("--wifi", "127.0.0.1:0", "--wifi-ap", "lab:W2R_TEST_AP_PASS", "--eeprom", str(image))
    link = str(tmp_path / "tty")
    dev = hil_serve(os.path.join(REC, "upright.csv"), speed=1, loop=True, link=link, extra=ap)
    assert dev.wait_line("wifi: ", timeout=300) == "wifi: the firmware opened no UDP socket within 3 s"
    assert "up" not in _wifi_frames(link)          # the build's network is not this access point

    r = run("wifi", link, "--ssid", "lab", "--spec", SPEC, cwd=str(owner))
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"wifi: {link} joins 'lab' now and at every start-up (its password from ")
    assert "correct horse" not in r.stdout + r.stderr
    assert _wifi_frames(link, "4")[-1] == "up"
    r = run("wifi", link, "--key", "--spec", SPEC, cwd=str(owner))
    assert r.returncode == 0 and "not shown" in r.stdout and new_key.hex() not in r.stdout, r.stderr
    assert dev.stop() == 0
    assert image.stat().st_size == 320 and b"correct horse" in image.read_bytes()[256:]

    # a power cycle: the stored network is joined at start-up, the stored key in force
    link = str(tmp_path / "tty2")
    dev = hil_serve(os.path.join(REC, "upright.csv"), speed=1, loop=True, link=link, extra=ap)
    line = dev.wait_line("wifi: ", timeout=300)
    assert line.startswith("wifi: udp://127.0.0.1:"), line
    url = line.split(": ", 1)[1]
    twin = tmp_path / "twin"
    twin.mkdir()
    (twin / "secrets.yaml").write_text("wifi_key: '%s'\n" % wifi.TWIN_KEY.hex())
    r = run("send", url, "stop", "--spec", SPEC, cwd=str(twin))       # the build's key: no more
    assert r.returncode == 1 and "its tag does not match the robot's key" in r.stderr, r.stderr
    # serial_only: a forget over WiFi, under the right key, is refused by the dispatcher
    host, port = wifi.parse(url)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    sock.sendto(wifi.IDENTIFY_REQ, (host, port))
    taken = _header_until(sock, lambda h, body: True)[6]
    sock.sendto(wifi.seal(new_key, taken + 1, Encoder(LAYOUT).encode("wifi_forget")), (host, port))
    serial_only = [n for n, _ in LAYOUT["ack_status"]].index("serial_only")
    refused = lambda h, body: any(f[2] == wifi.MSG_ACK and f[4] == 0x8F and f[6] == serial_only  # noqa: E731
                                  for f in wifi._frames(body))
    _header_until(sock, refused)
    sock.close()

    r = run("send", url, "stop", "--spec", SPEC, cwd=str(owner))      # the stored key
    assert r.returncode == 0 and "stop: acknowledged" in r.stdout, r.stderr
    r = run("wifi", link, "--forget", "--spec", SPEC, cwd=str(owner))
    assert r.returncode == 0 and "forgot the stored network and key" in r.stdout, r.stderr
    states = _wifi_frames(link, "4")
    assert states and states[-1] != "up", states     # back to the build's network: not this access point
    assert dev.stop() == 0
    assert image.stat().st_size == 256             # the USERROW erased
    assert new_key not in image.read_bytes()


def test_wifi_store_errors_are_one_sentence(tmp_path):
    (tmp_path / "secrets.yaml").write_text("wifi_password: 'short'\n")
    cases = [(("--ssid", "lab"), "wifi_password: 5 bytes, but a WPA2 passphrase is 8 to 63"),
             (("--ssid", "x" * 40), "--ssid: 40 bytes, but an SSID is 1 to 32"),
             (("--key",), "--key: no key: wifi_key in"),
             (("--ssid", "a", "--forget"), "not allowed with argument")]
    for args, words in cases:
        r = run("wifi", "/dev/null-robot", *args, "--spec", SPEC, cwd=str(tmp_path))
        assert r.returncode == 2 and words in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) <= 2 and r.stdout == ""
        assert "short'" not in r.stderr
    (tmp_path / "secrets.yaml").write_text("wifi_password: '%s'\n" % ("p" * 40))
    r = run("wifi", "/dev/null-robot", "--ssid", "s" * 25, "--spec", SPEC, cwd=str(tmp_path))
    assert r.returncode == 2 and "65 bytes together, but the robot's store (its USERROW) holds 60" in r.stderr
    r = run("wifi", "udp://127.0.0.1:9", "--forget", "--spec", SPEC)
    assert r.returncode == 2 and "set over USB only" in r.stderr
