#!/usr/bin/env python3
"""Cycles of the control work on an 8-bit AVR at 16 MHz (ATmega328P proxy
under simavr), and the CPU share at the spec's rates.

Where yasimavr is installed, the controller's own sections (inner step,
outer step with the IMU read, telemetry, the clock reads of a tick pass) are
taken from the real ATmega4809 program instead (bench/sim_avr4809.py: the
product ELF on yasimavr's atmega4809, every executed instruction re-timed
with the 4809's AVRxt table); each row says where its figure comes from,
and --no-sim gives the proxy's alone. The WiFi link is one of them: the
simulation runs a NINA-W102 model on SPI0 (bench/sim_avr4809.py
nina_model), the link comes up and streams telemetry to a host whose
datagram arrives every 100 ms, and what the link's poll spends beyond its
idle pass is counted per packet sent; its copy of each frame (Wifi::tee,
called from serial_write) is in the telemetry row then. The proxy's
separate WiFi program (firmware/bench/avr_wifi_cycles.cpp) still gives the
command tag check, which the product (no key built in) does not run, and
all of the link's rows under --no-sim.

Builds firmware/bench/avr_cycles.cpp (the real w2r::Controller on a board
that uses the Arduino core for pins) with `make -C firmware/avr bench`, runs
it in simavr, and reads the "W2R ..." lines it prints on the UART. Cycle
counts come from TIMER1 at clk/1 around each section, interrupts off.

    python3 bench/bench_avr_cycles.py          table
    python3 bench/bench_avr_cycles.py --json   machine-readable

Every run also writes hil/avr_loop_cycles.json (--costs-out FILE, '-' for
none): each controller section's mean and max cycles as measured here
(the idle pass, outer step with the IMU read, inner step, telemetry frame,
the encoder interrupt), which the HIL charges to its virtual clock as
loop() runs (hil/loopcost.py, hil/native/hil_cost.cpp): a firmware change
reaches the HIL's timing by re-running this bench.

The SPI bus time of the IMU read is added analytically (simavr does not
model the SPI clock): bytes per sample x 18 cycles at SCK = 8 MHz. The
benchmark board answers from a register model instead of the SPI data
register; for the sample burst it implements Board::spi_read (main.cpp
maps that onto SPI.transfer(buf, n)) by copying from the model, so the
figure is the firmware's own work plus the modelled bus time, as for the
single-byte transfers.

Everything the robot spends is counted: the three steps at their rates
(walking inputs, then rolling inputs turning full revolutions), the
telemetry's copy into the transmit ring of the firmware's USART driver
(firmware/src/w2r_usart.h, the code main.cpp runs; the core's Serial is not
linked), the driver's per-byte data-register-empty interrupt, and the
encoder interrupts at the top edge rate the
spec's motors can produce (no-load speed at the duty clamp on the full
battery, with each leg's encoder_decoding); interrupts are measured as the
cycles they steal, so vector entry and exit are in. The worst loop() pass
(sample, tick and telemetry due together) is timed and stretched by the
interrupts meanwhile, and checked against the 1 kHz tick.

The IMU is paced by its INT1 data-ready line: the benchmark board models
the line as the chip drives it (high while a routed XLDA/GDA flag is set;
the burst read clears the flags) and charges a port read (PIND) for each
read of it, as main.cpp reads pin 31 from VPORTC.IN on the megaAVR.
"IMU read" is therefore line + STATUS + burst per sample. The idle loop()
pass ("loop_pass": no sample, nothing due) is measured with the line low,
after two untimed passes that run the tick and the frame which came due
while the sections were driven one by one; before the INT1 pacing it ran
with a sample always pending and so timed an outer step, not an idle pass.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build" / "avr"
ELF = BUILD / "bench_cycles.elf"
WIFI_ELF = BUILD / "bench_wifi_cycles.elf"
# The WiFi link at full rate: a packet every SEND_PERIOD_US = 50 ms
# (w2r_wifi.h); commands: heartbeats at 4/s (a quarter of a 1 s link
# timeout) and a few a second more, 10/s in all.
WIFI_PACKETS_HZ = 20
WIFI_COMMANDS_HZ = 10
F_CPU = 16_000_000
SPI_CYCLES_PER_BYTE = 18
TARGET_MEAN = 25.0
TARGET_MAX = 35.0
ANSI = re.compile(r"\x1b\[[0-9;]*m")
# The HIL's loop() cost table (hil/loopcost.py reads it): each section's AVR
# cycles as this run measured them, so the HIL's virtual time follows the
# firmware's real cost whenever the bench is re-run, with no second copy.
COSTS = ROOT / "hil" / "avr_loop_cycles.json"


def write_costs(costs: dict, path: Path) -> None:
    """The table, whole or not at all (a reader never sees half a file)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(costs, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def fail(msg: str) -> "NoReturn":  # noqa: F821
    print(f"bench_avr_cycles: {msg}", file=sys.stderr)
    sys.exit(2)


def run() -> dict:
    for tool in ("avr-g++", "simavr", "make"):
        if shutil.which(tool) is None:
            fail(f"{tool} not found (apt-get install gcc-avr avr-libc arduino-core-avr simavr)")
    r = subprocess.run(["make", "-C", str(ROOT / "firmware" / "avr"), "bench", f"BUILD={BUILD}"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        fail(f"benchmark build failed:\n{r.stdout[-2000:]}{r.stderr[-2000:]}")
    # errors="replace": the telemetry frames go out on the UART too (binary)
    r = subprocess.run(["simavr", "-m", "atmega328p", "-f", str(F_CPU), str(ELF)],
                       capture_output=True, text=True, errors="replace", timeout=3600)
    res = parse(r.stdout + r.stderr)
    w = subprocess.run(["simavr", "-m", "atmega328p", "-f", str(F_CPU), str(WIFI_ELF)],
                       capture_output=True, text=True, errors="replace", timeout=600)
    res["wifi"] = parse_wifi(w.stdout + w.stderr)
    return res


def parse_wifi(text: str) -> dict:
    """firmware/bench/avr_wifi_cycles.cpp's sections: cycles (mean) and SPI bytes."""
    out = {}
    for line in ANSI.sub("", text).splitlines():
        parts = line.strip().rstrip(".").split()
        if len(parts) == 3 and parts[0] == "W2R" and parts[1] == "mulcheck":
            out["mulcheck"] = int(parts[2])
        elif len(parts) == 3 and parts[0] == "W2R" and parts[1].endswith("_bytes"):
            out.setdefault(parts[1][:-6], {})["bytes"] = int(parts[2])
        elif len(parts) == 6 and parts[0] == "W2R":
            out.setdefault(parts[1], {})["cycles"] = int(parts[4])
    if "nina_insert_128" not in out or "mulcheck" not in out:
        fail(f"no results from simavr for {WIFI_ELF.name}:\n{text[-2000:]}")
    if out["mulcheck"]:
        fail(f"the firmware's 16x16->32 multiplies (w2r_units.h) disagree with gcc's on {out['mulcheck']} "
             "operand pairs on the AVR: figures are not representative")
    return out


def wifi_rows(w: dict, micros: float) -> tuple:
    """The WiFi link at full rate as (rows, the dearest single poll): each
    poll() is one transfer (or one tag check), charged with its micros()
    call and its bytes' bus time at 8 MHz."""
    def t(name, n=1, extra_bytes=0):
        s = w[name]
        return n * (s["cycles"] + micros + (s.get("bytes", 0) + extra_bytes) * SPI_CYCLES_PER_BYTE)
    # a packet: beginPacket (16 B), the 12-byte header and the batch in
    # 128-byte pieces (5 frames of 63 B: three), endPacket; five replies
    packet = (t("nina_command_small", 1, 9) + t("nina_insert_128", 3) + t("nina_command_small")
              + t("nina_reply_small", 5))
    # a command in: avail, remote, read (three commands, two short replies,
    # the datagram), then the tag and CRC in a pass of their own
    command = (t("nina_command_small", 3) + t("nina_reply_small", 2) + t("nina_reply_datagram")
               + w["wifi_command_check"]["cycles"] + micros)
    rows = [
        ("WiFi: telemetry frame into the UDP batch", w["wifi_tee_frame"]["cycles"], "telemetry_hz"),
        (f"WiFi: one packet to the NINA ({WIFI_PACKETS_HZ}/s, 5 frames)", packet, WIFI_PACKETS_HZ),
        (f"WiFi: one command received + tag check ({WIFI_COMMANDS_HZ}/s)", command, WIFI_COMMANDS_HZ),
    ]
    worst = max(t("nina_insert_128"), t("nina_reply_datagram"), w["wifi_command_check"]["cycles"] + micros)
    return rows, worst


def parse(text: str) -> dict:
    """The figures from simavr's output of the benchmark program."""
    out = ANSI.sub("", text)
    res = {"sections": {}}
    for line in out.splitlines():
        line = line.strip().rstrip(".")
        i = line.find("W2R ")
        if i < 0:
            continue
        line = line[i:]
        parts = line.split()
        if parts[1] == "rates":
            res["inner_hz"], res["outer_hz"], res["telemetry_hz"] = map(int, parts[2:5])
        elif parts[1] == "spi_bytes_per_sample":
            res["spi_bytes"] = int(parts[2])
        elif parts[1] == "fault":
            res["fault"] = int(parts[2])
        elif parts[1] == "micros_calls":
            res["micros_calls"] = {"total": int(parts[2]), "passes": int(parts[3]), "max": int(parts[4])}
        elif parts[1] == "frame_bytes":
            res["frame_bytes"] = int(parts[2])
        elif parts[1] != "end":
            n, lo, mean, hi = map(int, parts[2:6])
            res["sections"][parts[1]] = {"n": n, "min": lo, "mean": mean, "max": hi}
    if "inner_hz" not in res or "outer_step" not in res["sections"]:
        fail(f"no results from simavr:\n{out[-2000:]}")
    if res.get("fault"):
        fail(f"the controller faulted during the benchmark (fault {res['fault']}): figures are not representative")
    return res


LI_ION_NOMINAL_V, LI_ION_FULL_V = 3.7, 4.2  # per cell: the pack's nominal and full-charge voltages


def full_charge_v(battery_v: float) -> float:
    """The spec's battery_v is the pack's nominal voltage (gait.yaml: two
    3.7 V 18650 cells); a freshly charged Li-ion cell holds 4.2 V, so the
    motors see 8.4 V, not 7.4, at the start of a run: 13 % more speed and
    as many more encoder edges."""
    cells = max(1, round(battery_v / LI_ION_NOMINAL_V))
    return cells * LI_ION_FULL_V


def edge_rates(spec_path=None) -> list:
    """Per leg: (quadrature edges/s at the fastest the spec's motors can turn
    it, encoder interrupts/s with its decoding). Fastest = no-load speed at
    the duty clamp on the fully charged battery (the plant model's motor
    figures: gait.yaml plant, else hil/device.py PLANT_DEFAULTS); a loaded
    leg is slower."""
    from w2r.codegen import load_spec
    from w2r.hil.device import PLANT_DEFAULTS
    model = load_spec(str(spec_path or ROOT / "gait.yaml"))
    plant = dict(PLANT_DEFAULTS)
    plant.update({k: v for k, v in (model.plant or {}).items() if v is not None})
    scale = min(1.0, model.driver["duty_limit"] * full_charge_v(model.robot["battery_v"]) / plant["rated_v"])
    out = []
    for leg in model.legs:
        edges = plant["no_load_rpm"] / 60.0 * scale * leg.counts_per_rev
        out.append((leg.name, edges, edges * leg.decoding / 4.0, leg.decoding))
    return out


def real_4809() -> dict:
    """What the proxy cannot run, counted on the real ATmega4809 program
    (firmware/avr4809/build.py's ELF, the AVRxt timings of
    firmware/avr4809/cycles.py): every interrupt handler it defines, by
    iom4809.h's vector names, the board's micros() (w2r_clock.h), and the TCB3 millis
    interrupt's rate from the variant's timers.h."""
    sys.path.insert(0, str(ROOT / "firmware" / "avr4809"))
    import build as avr4809
    import cycles
    try:
        inputs = avr4809.Inputs()
        report = avr4809.build()
    except avr4809.BuildError as e:
        fail(f"the ATmega4809 build is needed for the real handlers' cycles: {e}")
    header = (inputs.libc_include / "avr" / "iom4809.h").read_text()
    names = {int(n): name for name, n in re.findall(r"#define\s+(\w+)_vect_num\s+(\d+)", header)}
    vectors = {int(n): names.get(int(n), "?") for n in report["vectors"]}
    figs = cycles.real_figures(inputs.tool("avr-objdump"), Path(report["elf"]), vectors)
    timers = (inputs.framework / "variants" / "uno2018" / "timers.h").read_text()
    per_ovf = eval(re.search(r"#define\s+TIME_TRACKING_TICKS_PER_OVF\s+\((.*?)\)", timers).group(1)
                   .replace("TIME_TRACKING_TIMER_PERIOD",
                            re.search(r"#define\s+TIME_TRACKING_TIMER_PERIOD\s+(\w+)", timers).group(1)))
    divider = int(re.search(r"#define\s+TIME_TRACKING_TIMER_DIVIDER\s+(\d+)", timers).group(1))
    by_name = {vectors[n]: c for n, c in figs["interrupts"].items()}
    return {"compiler": report["compiler"], "vectors": {vectors[n]: c for n, c in figs["interrupts"].items()},
            "encoder_isr": max(c for name, c in by_name.items() if name.endswith("_PORT")),
            "tx_isr": next(c for name, c in by_name.items() if name.endswith("_DRE")),
            "millis_isr": next(c for name, c in by_name.items() if name.startswith("TCB")),
            "millis_hz": F_CPU / (per_ovf * divider), "micros": figs["micros"],
            "core_micros": figs["core_micros"]}


def sim_4809(trace_ms: float = 100.0):
    """The controller's sections as the real ATmega4809 program executes
    them (bench/sim_avr4809.py: the product ELF on yasimavr's atmega4809,
    every executed instruction re-timed with the AVRxt table), or None with
    the reason when yasimavr is not installed."""
    sys.path.insert(0, str(ROOT / "bench"))
    import sim_avr4809 as sim
    try:
        run = sim.simulate(trace_ms=trace_ms, wifi=True)
        a = sim.analyse(run)
    except sim.SimError as e:
        return None, str(e)
    os.unlink(run["trace"])
    a["telemetry_frames"] = len(run["telemetry"])
    a["crc_errors"] = run["dec"].stats.crc_errors
    return a, None


def analyse(res: dict, rates=None, real=None, sim=None) -> dict:
    s = dict(res["sections"])
    source = {k: "ATmega328P proxy (simavr, classic AVR timings)" for k in ("outer", "inner", "telemetry", "micros")}
    if sim:
        # the real program's own figures replace the proxy's where it has them
        src = "ATmega4809 ELF on yasimavr, AVRxt re-timed"
        for k, name in (("inner", "inner_step"), ("telemetry", "telemetry")):
            if sim[name].get("n"):
                s[name] = sim[name]
                source[k] = src

    spi = res.get("spi_bytes", 0) * SPI_CYCLES_PER_BYTE
    rates = rates if rates is not None else edge_rates()
    real = real if real is not None else real_4809()
    isr_per_s = sum(r[2] for r in rates)
    frame = res.get("frame_bytes", 63)
    outer = {k: s["outer_step"][k] + s["imu_read"][k] + spi for k in ("mean", "max")}
    if sim and sim["outer_step"].get("n"):
        # the IMU read with its real SPI bus wait, and the outer step
        outer = {k: sim["outer_step"][k] for k in ("mean", "max")}
        source["outer"] = "ATmega4809 ELF on yasimavr, AVRxt re-timed (SPI0 at its real SCK)"
    p = res["sections"]  # the proxy's own, for the old count
    fill = {k: p["telemetry"][k] - p["serial_copy_frame"]["mean"] for k in ("mean", "max")}
    p_outer = {k: p["outer_step"][k] + p["imu_read"][k] + spi for k in ("mean", "max")}
    # the handlers as the 4809 runs them: longest paths, so mean = max
    enc = {"mean": real["encoder_isr"], "max": real["encoder_isr"]}
    tx = {"mean": real["tx_isr"], "max": real["tx_isr"]}
    millis = {"mean": real["millis_isr"], "max": real["millis_isr"]}
    mc = res.get("micros_calls") or fail("the benchmark program did not count its micros() calls")
    micros = {"mean": mc["total"] / mc["passes"] * real["micros"], "max": mc["max"] * real["micros"]}
    source["micros"] = "proxy's call count x the 4809 ELF's Board::micros() (static AVRxt)"
    if sim and sim["micros_per_tick_pass"].get("n"):
        micros = {k: sim["micros_per_tick_pass"][k] for k in ("mean", "max")}
        source["micros"] = "ATmega4809 ELF on yasimavr, AVRxt re-timed (all clock reads of a tick pass)"
    isr_src = "4809 ELF, static longest path (firmware/avr4809/cycles.py)"
    iv = (sim or {}).get("isr") or {}
    ports = [v["mean"] for k, v in iv.items() if k.endswith("_PORT") and v.get("n")]
    if ports and iv.get("USART3_DRE", {}).get("n") and iv.get("TCB3_INT", {}).get("n"):
        # The mean column from the handlers' entries in the simulation (the
        # DRE handler's longest path is the frame's last byte, which also
        # turns the interrupt off); the worst column keeps the static
        # longest paths.
        enc = {"mean": max(ports), "max": enc["max"]}
        tx = {"mean": iv["USART3_DRE"]["mean"], "max": tx["max"]}
        millis = {"mean": iv["TCB3_INT"]["mean"], "max": millis["max"]}
        isr_src = ("4809 ELF: mean over the yasimavr run's entries, max the static longest path "
                   "(firmware/avr4809/cycles.py)")
    rows = [
        ("outer step: IMU read + estimator + gait", outer, res["outer_hz"], source["outer"]),
        ("inner step: 2 x PID + motors + stall watch", s["inner_step"], res["inner_hz"], source["inner"]),
        ("telemetry: fill + encode + CRC + copy into TX ring", s["telemetry"], res["telemetry_hz"],
         source["telemetry"]),
        (f"USART TX interrupt, per byte ({frame} B frames)", tx, frame * res["telemetry_hz"], isr_src),
        ("encoder interrupts at top speed (full charge), each", enc, round(isr_per_s), isr_src),
        ("core's millis timer (TCB3 interrupt), each", millis, round(real["millis_hz"]), isr_src),
        ("clock reads (Board::micros()) of a tick pass" if sim and source["micros"].startswith("ATmega4809")
         else f"Board::micros(), {mc['total'] / mc['passes']:.2f} (max {mc['max']}) calls per tick pass",
         micros, res["inner_hz"], source["micros"]),
    ]
    wifi_worst = 0
    w4809 = sim.get("wifi") if sim else None
    if w4809 and w4809.get("packets") and source["telemetry"].startswith("ATmega4809"):
        # The link as the real program runs it against the NINA model
        # (bench/sim_avr4809.py nina_model): every poll beyond its idle one,
        # packets and the datagrams that came in meanwhile (10/s), per packet
        # at the rate it sent them. Its telemetry copy (Wifi::tee, from
        # serial_write) is inside the telemetry row's 4809 figure. The
        # product has no command key (w2r_wifi.cpp), so no tag is checked
        # there: that is the proxy's figure, at the datagram rate.
        w = res.get("wifi") or {}
        hz = w4809["packets"] / (sim["window_ms"] / 1000.0)
        rows.append(("WiFi link: packets to the NINA + datagrams in, per packet",
                     {"mean": w4809["per_packet"], "max": w4809["per_packet"]}, round(hz),
                     "ATmega4809 ELF on yasimavr, AVRxt re-timed (NINA model on SPI0)"))
        tag = (w["wifi_command_check"]["cycles"] + real["micros"]) if w.get("wifi_command_check") else 0
        if tag:
            rows.append((f"WiFi: a command's tag + CRC check ({WIFI_COMMANDS_HZ}/s)", {"mean": tag, "max": tag},
                         WIFI_COMMANDS_HZ, "ATmega328P proxy (simavr, firmware/bench/avr_wifi_cycles.cpp)"))
        wifi_worst = max(w4809["dearest_poll"], tag)
    elif res.get("wifi"):
        wrows, wifi_worst = wifi_rows(res["wifi"], real["micros"])
        rows += [(name, {"mean": cyc, "max": cyc}, res["telemetry_hz"] if hz == "telemetry_hz" else hz,
                  "ATmega328P proxy (simavr, firmware/bench/avr_wifi_cycles.cpp)")
                 for name, cyc, hz in wrows]
    table = []
    total_mean = total_max = 0.0
    for name, c, hz, src in rows:
        sm = 100.0 * c["mean"] * hz / F_CPU
        sx = 100.0 * c["max"] * hz / F_CPU
        total_mean += sm
        total_max += sx
        table.append({"step": name, "mean_cycles": c["mean"], "max_cycles": c["max"], "hz": hz,
                      "us": c["mean"] / (F_CPU / 1e6), "share_mean": sm, "share_max": sx, "source": src})
    # What the count left out before: interrupts, the serial copy, roll inputs.
    old_mean = 100.0 * (p_outer["mean"] * res["outer_hz"] + p["inner_step"]["mean"] * res["inner_hz"]
                        + fill["mean"] * res["telemetry_hz"]) / F_CPU
    old_max = 100.0 * (p_outer["max"] * res["outer_hz"] + p["inner_step"]["max"] * res["inner_hz"]
                       + fill["max"] * res["telemetry_hz"]) / F_CPU
    # The worst loop() pass (sample, tick and frame due at once; the frame
    # goes a pass later), stretched by the interrupts that keep arriving.
    irq_share = (enc["max"] * isr_per_s + tx["max"] * frame * res["telemetry_hz"]
                 + millis["max"] * real["millis_hz"]) / F_CPU
    # + the WiFi's one poll in the same pass, its dearest (main.cpp's loop())
    pass_cycles = s["worst_pass"]["max"] + spi + mc["max"] * real["micros"] + wifi_worst
    stretched = pass_cycles / (1.0 - irq_share)
    tick = F_CPU / res["inner_hz"]
    idle = sim["idle_pass"] if sim and sim["idle_pass"].get("n") else {k: s["loop_pass"]["mean"] for k in ("mean", "max")}
    loop_costs = {
        "f_cpu_hz": F_CPU,
        "written_by": "bench/bench_avr_cycles.py",
        "sections": {name: {"mean": round(float(c["mean"]), 1), "max": round(float(c["max"]), 1)}
                     for name, c in (("pass", idle), ("outer", outer), ("inner", s["inner_step"]),
                                     ("telemetry", s["telemetry"]), ("encoder_isr", enc))},
        "sources": {"pass": ("ATmega4809 ELF on yasimavr, AVRxt re-timed (an idle loop() pass)" if sim
                             and sim["idle_pass"].get("n") else "ATmega328P proxy (simavr): an idle loop() pass"),
                    "outer": source["outer"], "inner": source["inner"], "telemetry": source["telemetry"],
                    "encoder_isr": isr_src},
    }
    return {"rows": table, "loop_costs": loop_costs, "total_share_mean": total_mean, "total_share_max": total_max,
            "old_share_mean": old_mean, "old_share_max": old_max,
            "target_mean": TARGET_MEAN, "target_max": TARGET_MAX,
            "worst_pass_cycles": pass_cycles, "worst_pass_stretched": stretched, "wifi_worst_poll_cycles": wifi_worst,
            "worst_pass_us": stretched / (F_CPU / 1e6), "tick_missed": stretched > tick,
            "edge_rates": [{"leg": n, "edges_per_s": e, "isr_per_s": i, "decoding": d} for n, e, i, d in rates],
            "encoder_isr_cycles": enc["mean"], "serial_copy_cycles": s["serial_copy_frame"]["mean"],
            "proxy_encoder_isr_cycles": s["encoder_isr"]["mean"], "proxy_tx_isr_cycles": s["tx_isr_byte"]["mean"],
            "real_4809": real,
            "pid_update_cycles": s.get("pid_update", {}).get("mean"),
            "loop_pass_cycles": s["loop_pass"]["mean"], "spi_bytes": res.get("spi_bytes"), "raw": res,
            "sim_4809": sim, "sources": source}


LIMITS = """What the ATmega328P proxy cannot tell about the ATmega4809: the same AVR
instruction set and cycle counts for the firmware's own code, including its
USART driver and encoder handler (the same C++ on both chips), but the
megaAVR's interrupt entry is its own (its CPUINT and vector table; the
vectors here are the 328P's pin-change and USART0 vectors), its USART3
registers sit in extended I/O (lds/sts, as UDR0 / UCSR0B do here) and its
port handler reads VPORTx (single-cycle I/O there, PINx here). The proxy's
one pin-change handler serves both legs (pins 10-13 are all PORTB on a
328P); on the UNO WiFi Rev2 the front leg's channel A is PB1 and the rear's
PE2, so each port handler decodes one leg: the figure here is the dearer
one. With 2x decoding a leg whose A and B lines share a port takes its sense
from one xor of the port byte: both legs here (PORTB), the rear leg there
(PE2 / PE1); the front leg's (PB1 / PE0) compares two extracted levels, a
few cycles more, within what the proxy's second leg test costs here. (The
4809's own handlers are assembly, w2r_encoder_ports.h: their rows above are
that ELF's, not this C++ handler's.) The
16x16->32 products are inline MULs (checked against gcc's on this chip:
W2R mulcheck). Not counted: the receive interrupt (about as dear as the transmit one
a byte), since the host sends a few bytes per command (and per heartbeat
when safety.link_timeout_s is set), not a stream. SPI bus time is modelled
(18 cycles a byte at 8 MHz), not simulated; the IMU's chip select and
data-ready line are single port accesses as in main.cpp (PORTB OUTCLR /
OUTSET and VPORTC.IN there, PORTC / PIND here), and the motor PWM is
written to the timer compare registers as main.cpp does (w2r_pwm.h).
Figures are the proxy's, +-10 % or so for the interrupt parts on the real
board."""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--simavr-output", metavar="FILE",
                    help="analyse a saved simavr run of build/avr/bench_cycles.elf instead of building and running it")
    ap.add_argument("--no-sim", action="store_true",
                    help="the ATmega328P proxy's figures only (no ATmega4809 simulation)")
    ap.add_argument("--trace-ms", type=float, default=100.0,
                    help="simulated milliseconds of the ATmega4809 run that are re-timed (default 100)")
    ap.add_argument("--costs-out", metavar="FILE", default=str(COSTS),
                    help="where the HIL's per-section loop() cost table goes (default %(default)s; '-': nowhere)")
    args = ap.parse_args(argv)
    sim, why = (None, "--no-sim") if args.no_sim else sim_4809(args.trace_ms)
    if args.simavr_output:
        try:
            text = open(args.simavr_output, encoding="utf-8", errors="replace").read()
        except OSError as e:
            fail(f"{args.simavr_output}: {e.strerror}")
        a = analyse(parse(text), sim=sim)
    else:
        a = analyse(run(), sim=sim)
    if args.costs_out != "-":
        write_costs(a["loop_costs"], Path(args.costs_out))
    if args.json:
        print(json.dumps(a, indent=2))
        return 0
    def say(*x, **k):
        print(*x, file=sys.stderr, **k)

    say("walk2roll control work on an ATmega328P at 16 MHz (simavr; the ATmega4809 runs the same AVR core)")
    say(f"{'step':52} {'cycles mean':>11} {'max':>7} {'us':>7} {'rate /s':>8} {'CPU mean':>9} {'CPU max':>8}")
    for r in a["rows"]:
        say(f"{r['step']:52} {r['mean_cycles']:>11} {r['max_cycles']:>7} {r['us']:>7.0f} {r['hz']:>8} "
              f"{r['share_mean']:>8.1f}% {r['share_max']:>7.1f}%   [{r['source']}]")
    if sim:
        say(f"  ATmega4809 run (bench/sim_avr4809.py): {sim['window_ms']:.0f} ms of the product ELF re-timed, "
            f"{sim['passes']} loop() passes, {sim['telemetry_frames']} telemetry frames ({sim['crc_errors']} CRC errors); "
            f"the whole program busy {sim['busy_share']:.1f} % of that time, interrupts {sim['isr_share']:.1f} % "
            f"(at its encoder rate, not top speed); its longest loop() pass {sim['longest_pass']} cycles, "
            f"an idle pass {sim['idle_pass'].get('mean')}")
    else:
        say(f"  no ATmega4809 simulation ({why}): the controller's figures are the proxy's")
    ok = a["total_share_mean"] <= TARGET_MEAN and a["total_share_max"] <= TARGET_MAX and not a["tick_missed"]
    say(f"AVR CPU: mean {a['total_share_mean']:.1f} %, worst {a['total_share_max']:.1f} % (everything included)"
          f"   targets mean <= {TARGET_MEAN:.0f} %, worst <= {TARGET_MAX:.0f} %: {'meet' if ok else 'MISS'}")
    say(f"  the old count (no interrupts, no serial copy) of this same run: mean {a['old_share_mean']:.1f} %, "
          f"worst {a['old_share_max']:.1f} %")
    say(f"  worst loop() pass (sample + tick + frame due together, + the WiFi's dearest poll "
        f"{a['wifi_worst_poll_cycles']:.0f}): {a['worst_pass_cycles']:.0f} cycles, "
          f"{a['worst_pass_us']:.0f} us with the interrupts arriving meanwhile; 1 kHz tick "
          f"{'MISSED' if a['tick_missed'] else 'kept'}")
    for e in a["edge_rates"]:
        say(f"  {e['leg']} encoder at top speed: {e['edges_per_s']:.0f} edges/s, {e['decoding']}x decoding -> "
              f"{e['isr_per_s']:.0f} interrupts/s")
    say(f"  PID update alone: {a['pid_update_cycles']} cycles; one frame's copy into the TX ring: "
          f"{a['serial_copy_cycles']} cycles; IMU read {a['spi_bytes']} SPI bytes per sample; "
          f"idle loop() pass {a['loop_pass_cycles']} cycles")
    r4 = a["real_4809"]
    say(f"  from the ATmega4809 ELF ({r4['compiler']}, AVRxt timings, longest paths incl. entry): encoder handler "
        f"{r4['encoder_isr']} cycles (proxy {a['proxy_encoder_isr_cycles']}), USART DRE {r4['tx_isr']} "
        f"(proxy {a['proxy_tx_isr_cycles']}), TCB3 millis {r4['millis_isr']} at {r4['millis_hz']:.1f} Hz, "
        f"Board::micros() {r4['micros']} (w2r_clock.h; the core's micros() {r4['core_micros']})")
    say(LIMITS)
    # stdout: the README table's row, as `make bench` collects it
    print("| `bench/bench_avr_cycles.py` | everything the robot spends on a 16 MHz AVR: "
          + ("the controller's sections and the WiFi link (NINA model on SPI0) from the real ATmega4809 ELF on yasimavr "
             "(AVRxt re-timed, bench/sim_avr4809.py), "
             "the rest from the ATmega328P proxy (simavr) " if sim else "ATmega328P proxy (simavr; deterministic, one run) ")
          + "+ the ATmega4809 ELF's own handlers, millis timer and micros() (AVRxt cycles): "
          "encoder ISRs at top speed on a full charge, serial copy + TX interrupt, roll inputs, worst pass | "
          "**AVR CPU: mean %.1f %%, worst %.1f %% (everything included)**; 1 kHz tick %s; the old count (no interrupts, "
          "no serial copy, walking inputs) %.1f %% / %.1f %% | mean <= %.0f %%, worst <= %.0f %% |"
          % (a["total_share_mean"], a["total_share_max"], "MISSED in the worst pass" if a["tick_missed"] else "kept",
             a["old_share_mean"], a["old_share_max"], TARGET_MEAN, TARGET_MAX), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
