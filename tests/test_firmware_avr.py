"""The AVR cross-build is a test (design.md): the whole firmware - main.cpp,
the core library and the generated tables - builds with Debian's avr-gcc
against the Arduino AVR core for the ATmega328P proxy and fits it.

Skipped when avr-g++ or the Arduino core is absent, unless
W2R_REQUIRE_TOOLCHAINS=1 (CI), where a missing toolchain is a failure.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from toolchains import avr_proxy_make, skip_unless

ROOT = Path(__file__).resolve().parents[1]
CORE = Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino")
FLASH_MAX = 32256
RAM_MAX = 2048


def _need(ok: bool, what: str):
    skip_unless(ok, f"{what} missing (apt-get install gcc-avr avr-libc arduino-core-avr)")


# The proxy build and its cycle-counted run (2-4 s of CPU each): the slow
# tier's; the ATmega4809 build (test_firmware_4809.py) is avr-gcc's in make test.
@pytest.mark.slow
def test_avr_proxy_build_fits(tmp_path_factory):
    _need(shutil.which("avr-g++") is not None, "avr-g++")
    _need(CORE.is_dir(), f"Arduino AVR core ({CORE})")
    _need(shutil.which("make") is not None, "make")
    build, r = avr_proxy_make(tmp_path_factory)
    print(r.stdout[-800:])
    assert r.returncode == 0, f"AVR build failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    assert (build / "walk2roll.elf").is_file()
    m_flash = re.search(r"flash:\s+(\d+) / (\d+) B", r.stdout)
    m_ram = re.search(r"RAM:\s+(\d+) / (\d+) B", r.stdout)
    assert m_flash and m_ram, "the build did not print its size report"
    flash, ram = int(m_flash.group(1)), int(m_ram.group(1))
    assert flash <= FLASH_MAX, f"flash {flash} B > {FLASH_MAX} B"
    assert ram <= RAM_MAX, f"RAM {ram} B > {RAM_MAX} B"
    # Static RAM must leave the stack room for a telemetry encode and an ISR.
    assert RAM_MAX - ram >= 512, f"only {RAM_MAX - ram} B left for the stack"
    # What the report claims is what avr-size says.
    out = subprocess.run(["avr-size", "-A", str(build / "walk2roll.elf")], capture_output=True, text=True).stdout
    sec = {l.split()[0]: int(l.split()[1]) for l in out.splitlines() if l.startswith(".") and len(l.split()) >= 2}
    assert flash == sec[".text"] + sec.get(".data", 0)
    assert ram == sec.get(".data", 0) + sec.get(".bss", 0) + sec.get(".noinit", 0)


@pytest.mark.slow
def test_avr_multiplies_match_the_compilers_on_the_chip(tmp_path_factory):
    """The 16x16->32 products the PID, estimator and unit conversions use
    are inline AVR assembly on the chip (w2r_units.h), C natively: the WiFi
    cycle benchmark program (the controller's one has no room) checks them on the simulated AVR against gcc's own
    products (libgcc) over the operand edges and 3000 pseudo-random pairs."""
    _need(shutil.which("avr-g++") is not None, "avr-g++")
    _need(CORE.is_dir(), f"Arduino AVR core ({CORE})")
    _need(shutil.which("simavr") is not None, "simavr")
    build, r = avr_proxy_make(tmp_path_factory, "bench")
    assert r.returncode == 0, f"benchmark build failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    r = subprocess.run(["simavr", "-m", "atmega328p", "-f", "16000000", str(build / "bench_wifi_cycles.elf")],
                       capture_output=True, text=True, errors="replace", timeout=600)
    got = re.findall(r"W2R mulcheck (\d+)", r.stdout + r.stderr)
    assert got == ["0"], (r.stdout + r.stderr)[-2000:]
