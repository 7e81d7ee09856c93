"""The live view's strip chart: theta_G and both legs over the last seconds,
drawn in braille cells (2 x 4 dots each) in the rows a tall terminal has
spare (host/view.render).

Two bands share one time axis: theta_G over -180..180 deg, and the legs
over their mechanical range, so a 1 deg leg error is visible next to a
360 deg roll.
"""
from __future__ import annotations

from collections import deque

SPAN_S = 5.0          # the chart's window: about five revolutions of a rolling robot
MIN_ROWS = 8          # header, two bands of 3 rows, the time axis
LABEL = 8             # the left margin: the bands' value labels, as the gauge's "  (deg) "
COLOURS = {"theta_G": "yellow", "front": "green", "rear": "magenta"}

# braille dot bits by (column, row) inside a cell (Unicode 2800-28FF)
_DOT = {(0, 0): 0x01, (0, 1): 0x02, (0, 2): 0x04, (1, 0): 0x08, (1, 1): 0x10, (1, 2): 0x20,
        (0, 3): 0x40, (1, 3): 0x80}


class Trace:
    """The last SPAN_S of telemetry: (t s, theta_G deg, front deg, rear deg)."""

    def __init__(self, span_s: float = SPAN_S):
        self.span_s = span_s
        self.samples: deque = deque()

    def add(self, tel: dict) -> None:
        t = tel["t_ms"] / 1000.0
        if self.samples and t < self.samples[-1][0]:
            self.samples.clear()          # the device restarted: its clock began again
        self.samples.append((t, tel["theta_cdeg"] / 100.0, tel["front_cdeg"] / 100.0, tel["rear_cdeg"] / 100.0))
        while self.samples and self.samples[0][0] < t - self.span_s:
            self.samples.popleft()


class _Canvas:
    def __init__(self, cols: int, rows: int):
        self.cols, self.rows = cols, rows
        self.bits = [[0] * cols for _ in range(rows)]
        self.colour = [[None] * cols for _ in range(rows)]

    def dot(self, x: int, y: int, colour: str) -> None:
        if 0 <= x < 2 * self.cols and 0 <= y < 4 * self.rows:
            c, r = x // 2, y // 4
            self.bits[r][c] |= _DOT[(x % 2, y % 4)]
            self.colour[r][c] = colour

    def line(self, points, lo: float, hi: float, colour: str, wrap: bool) -> None:
        """points: (x dot, value); consecutive samples joined by a vertical
        run, except across theta_G's wrap from -180 to 180 (wrap)."""
        ydots = 4 * self.rows - 1
        to_y = lambda v: round((hi - min(max(v, lo), hi)) / (hi - lo) * ydots)  # noqa: E731
        prev = None
        for x, v in points:
            y = to_y(v)
            if prev is not None and not (wrap and abs(v - prev[1]) > (hi - lo) / 2):
                y0 = to_y(prev[1])
                for yy in range(min(y0, y), max(y0, y) + 1):
                    self.dot(x if yy != y0 else prev[0], yy, colour)
            self.dot(x, y, colour)
            prev = (x, v)

    def texts(self, labels):
        from rich.text import Text
        out = []
        for r in range(self.rows):
            t = Text(labels.get(r, "").rjust(LABEL - 1)[:LABEL - 1] + " ", style="dim")
            run, style = "", None       # cells of one colour appended as one span
            for c in range(self.cols):
                cs = self.colour[r][c] or "dim"
                if cs != style and run:
                    t.append(run, style=style)
                    run = ""
                style = cs
                run += chr(0x2800 + self.bits[r][c])
            t.append(run, style=style)
            out.append(t)
        return out


def rows(trace: Trace, inner: int, height: int, ranges: dict) -> list:
    """The chart as `height` rich Text lines of `inner` cells, or [] when
    height is under MIN_ROWS or there is nothing to draw yet."""
    from rich.text import Text
    if height < MIN_ROWS or len(trace.samples) < 2:
        return []
    cols = inner - LABEL
    bands = height - 2
    h_theta = (bands + 1) // 2
    h_legs = bands - h_theta
    t_end = trace.samples[-1][0]
    xdots = 2 * cols - 1
    to_x = lambda t: round((t - (t_end - trace.span_s)) / trace.span_s * xdots)  # noqa: E731
    theta = _Canvas(cols, h_theta)
    theta.line([(to_x(s[0]), s[1]) for s in trace.samples], -180.0, 180.0, COLOURS["theta_G"], wrap=True)
    lo = min(ranges.get("front", (-10.0, 45.0))[0], ranges.get("rear", (-10.0, 45.0))[0])
    hi = max(ranges.get("front", (-10.0, 45.0))[1], ranges.get("rear", (-10.0, 45.0))[1])
    legs = _Canvas(cols, h_legs)
    for i, leg in ((2, "front"), (3, "rear")):
        legs.line([(to_x(s[0]), s[i]) for s in trace.samples], lo, hi, COLOURS[leg], wrap=False)
    head = Text.assemble((f"last {trace.span_s:g} s: ", "dim"), ("theta_G", f"bold {COLOURS['theta_G']}"),
                         (" (deg, -180..180)   legs: ", "dim"), ("front", f"bold {COLOURS['front']}"), " ",
                         ("rear", f"bold {COLOURS['rear']}"), (f" (deg, {lo:g}..{hi:g})", "dim"))
    out = [head]
    zero_row = round((4 * h_theta - 1) / 2) // 4
    out += theta.texts({0: "180°", zero_row: "0°", h_theta - 1: "-180°"})
    out += legs.texts({0: f"{hi:g}°", h_legs - 1: f"{lo:g}°"})
    left, right = f"-{trace.span_s:g} s", "now"
    out.append(Text(" " * LABEL + left + " " * max(1, cols - len(left) - len(right)) + right, style="dim"))
    return out
