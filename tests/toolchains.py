"""The rule for tests that need a system tool (gcc-avr, simavr, pio, ...):
skip with a clear reason where the tool is absent, except when
W2R_REQUIRE_TOOLCHAINS=1 (set by .ci/run): then a missing tool fails."""
from __future__ import annotations

import os
import shutil

import pytest


def require_tool(*names: str) -> str:
    for name in names:
        path = shutil.which(name)
        if path:
            return path
    reason = f"{' / '.join(names)} not installed (apt-get install gcc-avr avr-libc arduino-core-avr arduino-mk simavr)"
    if os.environ.get("W2R_REQUIRE_TOOLCHAINS") == "1":
        pytest.fail(f"W2R_REQUIRE_TOOLCHAINS=1 but {reason}")
    pytest.skip(reason)
