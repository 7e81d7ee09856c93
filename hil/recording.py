"""IMU recordings: load, validate and resample (format in design.md).

A recording is a CSV with at least the columns ``t_s,ax_g,ay_g,az_g,gx_dps,
gy_dps,gz_dps``; extra columns (a telemetry log has many) are ignored, and
lines starting with ``#`` are comments.  Every problem is reported as one
sentence ``FILE:LINE: message`` in a :class:`RecordingError`, so the command
line can print it and exit 2 without a traceback.
"""

import csv
import math
import re

import numpy as np

COLUMNS = ("t_s", "ax_g", "ay_g", "az_g", "gx_dps", "gy_dps", "gz_dps")
CHANNELS = COLUMNS[1:]
MODES = ("stop", "walk", "roll")


class RecordingError(ValueError):
    """A recording that cannot be replayed; str() is the one-line message."""


class Recording:
    """A validated recording: ``t`` (N,) seconds and ``data`` (N, 6).

    ``data`` columns are ax, ay, az (g) and gx, gy, gz (deg/s).  ``comments``
    keeps the ``#`` lines (without the ``#``), ``modes`` the parsed
    ``# modes: walk@0 roll@3.8`` schedule when the file has one.
    """

    def __init__(self, path, t, data, comments=(), modes=()):
        self.path = str(path)
        self.t = np.asarray(t, dtype=float)
        self.data = np.asarray(data, dtype=float)
        self.comments = list(comments)
        self.modes = list(modes)

    @property
    def duration_s(self):
        return float(self.t[-1] - self.t[0])

    def __len__(self):
        return len(self.t)

    def period_s(self):
        """Length of one lap when looping: the span plus one mean sample step,
        so the last sample is followed by the first one a step later."""
        return self.duration_s + self.duration_s / (len(self.t) - 1)

    def times(self, rate_hz, end_s=None, loop=False):
        """Sample times (s, from the recording's start) at ``rate_hz``.

        Without ``loop`` the times stop at ``end_s`` or at the recording's
        end, whichever is first; with ``loop`` ``end_s`` is required.
        """
        if rate_hz <= 0:
            raise ValueError("rate_hz must be positive")
        if loop and end_s is None:
            raise ValueError("looping needs an explicit end_s")
        if loop:
            stop = end_s
        else:
            stop = self.duration_s if end_s is None else min(end_s, self.duration_s)
        # k / rate, not cumulative sums, so the grid is exact and matches the
        # C++ model's sample times bit for bit.
        n = int(math.floor(stop * rate_hz + 1e-9)) + 1
        return np.arange(n) / rate_hz

    def sample(self, times, loop=False):
        """Linearly interpolated (len(times), 6) values at ``times`` (s from start)."""
        times = np.asarray(times, dtype=float)
        rel = self.t - self.t[0]
        if loop:
            period = self.period_s()
            times = np.mod(times, period)
            # Close the lap: the first sample again, one period on.
            rel = np.append(rel, period)
            data = np.vstack([self.data, self.data[:1]])
        else:
            data = self.data
        return np.stack([np.interp(times, rel, data[:, c]) for c in range(data.shape[1])], axis=1)

    def resample(self, rate_hz, end_s=None, loop=False):
        """(times, values) on the grid of :meth:`times`."""
        times = self.times(rate_hz, end_s, loop)
        return times, self.sample(times, loop)


_MODE_RE = re.compile(r"^(stop|walk|roll)@([0-9]+(?:\.[0-9]*)?)$")


def parse_modes(text, where):
    """Parse ``walk@0 roll@3.8`` into [(seconds, mode)]; where = 'FILE:LINE'."""
    out = []
    for item in text.split():
        m = _MODE_RE.match(item)
        if not m:
            raise RecordingError("%s: mode schedule item %r is not MODE@SECONDS with MODE one of %s"
                                 % (where, item, "/".join(MODES)))
        out.append((float(m.group(2)), m.group(1)))
    return sorted(out)


def load(path):
    """Read and validate a recording file; raises RecordingError."""
    name = str(path)
    try:
        with open(path, encoding="utf-8", newline="") as f:
            text = f.read()
    except UnicodeDecodeError as e:
        raise RecordingError("%s: not a text file (%s)" % (name, e.reason)) from None
    except OSError as e:
        raise RecordingError("%s: cannot read the recording: %s" % (name, e.strerror or e)) from None
    return parse(text, name)


def parse(text, name="<recording>"):
    """Validate CSV text; see :func:`load`."""
    comments, modes = [], []
    header = None
    index = None
    times, rows = [], []
    prev_t = prev_text = prev_line = None
    lines = text.splitlines()
    for lineno, row in _rows(lines):
        where = "%s:%d" % (name, lineno)
        if row is None:
            body = lines[lineno - 1].lstrip()[1:].strip()
            comments.append(body)
            if body.startswith("modes:") and header is None:
                modes = parse_modes(body[len("modes:"):], where)
            continue
        if header is None:
            header = [h.strip() for h in row]
            missing = [c for c in COLUMNS if c not in header]
            if missing:
                raise RecordingError("%s: missing column%s %s (the header needs %s)"
                                     % (where, "s" if len(missing) > 1 else "",
                                        ", ".join(missing), ",".join(COLUMNS)))
            index = [header.index(c) for c in COLUMNS]
            continue
        if len(row) < len(header):
            raise RecordingError("%s: %d fields where the header has %d"
                                 % (where, len(row), len(header)))
        values = []
        for col, i in zip(COLUMNS, index):
            cell = row[i].strip()
            try:
                v = float(cell)
            except ValueError:
                raise RecordingError("%s: %s value %r is not a number" % (where, col, cell)) from None
            if not math.isfinite(v):
                raise RecordingError("%s: %s value %r is not finite" % (where, col, cell))
            values.append(v)
        if prev_t is not None and values[0] <= prev_t:
            raise RecordingError("%s: t_s %s is not after %s on line %d (time must strictly increase)"
                                 % (where, row[index[0]].strip(), prev_text, prev_line))
        prev_t, prev_text, prev_line = values[0], row[index[0]].strip(), lineno
        times.append(values[0])
        rows.append(values[1:])
    end = "%s:%d" % (name, max(len(lines), 1))
    if header is None:
        raise RecordingError("%s: empty recording: no header line (expected %s)" % (end, ",".join(COLUMNS)))
    if len(rows) < 2:
        raise RecordingError("%s: a recording needs at least two samples, found %d"
                             % (end, len(rows)))
    return Recording(name, times, rows, comments, modes)


def _rows(lines):
    """(line number, fields) per non-blank line; fields None for a comment line."""
    for lineno, line in enumerate(lines, 1):
        if line.lstrip().startswith("#"):
            yield lineno, None
        elif not line.strip():
            continue
        else:
            yield lineno, next(csv.reader([line]))
