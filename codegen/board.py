"""Facts about the boards a spec may name (design.md, Board facts)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Board:
    """What a spec may wire on one board."""
    name: str
    digital_pins: frozenset
    pwm_pins: frozenset
    reserved: dict          # pin -> what uses it (never free for wiring)
    imu_cs_pin: int
    imu_int_pin: int
    # Arduino pin -> (port letter, bit) of the MCU: for port interrupt
    # handlers (encoders) and the HIL's port model. Empty: not a port MCU.
    port_pins: dict = None


UNO_WIFI_REV2 = Board(
    name="uno_wifi_rev2",
    digital_pins=frozenset(range(0, 22)),
    # analogWrite gives ~977 Hz PWM on these; pin 11 has none on this board
    pwm_pins=frozenset({3, 5, 6, 9, 10}),
    reserved={0: "Serial RX", 1: "Serial TX"},
    imu_cs_pin=30,
    imu_int_pin=31,
    # ATmega4809 pins of the board (ArduinoCore-megaavr variant uno2018).
    port_pins={0: ("C", 5), 1: ("C", 4), 2: ("A", 0), 3: ("F", 5), 4: ("C", 6), 5: ("B", 2), 6: ("F", 4),
               7: ("A", 1), 8: ("E", 3), 9: ("B", 0), 10: ("B", 1), 11: ("E", 0), 12: ("E", 1), 13: ("E", 2),
               14: ("D", 0), 15: ("D", 1), 16: ("D", 2), 17: ("D", 3), 18: ("D", 4), 19: ("D", 5),
               20: ("A", 2), 21: ("A", 3), 22: ("C", 3), 23: ("A", 5), 24: ("A", 4), 25: ("D", 6),
               26: ("B", 5), 27: ("B", 4), 28: ("A", 6), 29: ("A", 7), 30: ("B", 3), 31: ("C", 7),
               32: ("C", 0), 33: ("C", 1), 34: ("C", 2), 35: ("F", 2), 36: ("F", 3), 37: ("F", 0),
               38: ("F", 1), 39: ("D", 7), 40: ("F", 6)},
)

BOARDS = {b.name: b for b in (UNO_WIFI_REV2,)}

# LSM6DS3 output data rates (Hz) and their CTRL1_XL / CTRL2_G ODR codes.
ODR_CODES = {12.5: 1, 26: 2, 52: 3, 104: 4, 208: 5, 416: 6, 833: 7, 1660: 8}
# Accelerometer full scale (g) -> (CTRL1_XL low nibble, mg per LSB), datasheet
# (FS_XL in bits 3:2: 00 = 2 g, 01 = 16 g, 10 = 4 g, 11 = 8 g).
ACCEL_FS = {2: (0x0, 0.061), 4: (0x8, 0.122), 8: (0xC, 0.244), 16: (0x4, 0.488)}
# Gyroscope full scale (dps) -> (CTRL2_G low nibble, mdps per LSB), datasheet
# (FS_G in bits 3:2; 125 dps is selected by FS_125, bit 1, instead).
GYRO_FS = {125: (0x2, 4.375), 250: (0x0, 8.75), 500: (0x4, 17.5), 1000: (0x8, 35.0), 2000: (0xC, 70.0)}
WHO_AM_I = {"lsm6ds3": 0x69, "lsm6ds3trc": 0x6A}
