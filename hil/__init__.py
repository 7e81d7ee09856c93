"""w2r.hil: the unmodified firmware compiled natively against an Arduino shim,
with an LSM6DS3 model fed by IMU recordings, a motor/encoder leg plant and a
virtual clock, served on a pseudo-terminal (``w2r-hil``).

Modules: recording (load/validate/resample CSV recordings), build (cached
native build), device (ctypes driver), cli (``w2r-hil serve|run``).
"""
