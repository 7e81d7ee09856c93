"""The monitor's live view (`w2r-host monitor` on a terminal): theta_G's
dial, the legs' bars against their targets and range, the state and
mode, the board's and the link's lines and, on a tall terminal, the strip
chart (host/strip.py); rendered with rich from the Monitor's state."""
from __future__ import annotations

_ARROWS = "↑↗→↘↓↙←↖"


def _dial(theta: float) -> str:
    # Paper convention: forward (clockwise, seen with forward to the right)
    # rolling makes theta decrease, so theta = -90 points forward (→).
    k = int(round((-theta % 360) / 45.0)) % 8
    return _ARROWS[k]


def _bar(value: float, lo: float, hi: float, width: int = 25, target=None, zero=None) -> str:
    cells = ["─"] * width

    def pos(x):
        x = min(max(x, lo), hi)
        return int(round((x - lo) / (hi - lo) * (width - 1))) if hi > lo else 0

    if zero is not None and lo <= zero <= hi:
        cells[pos(zero)] = "┼"
    if target is not None:
        cells[pos(target)] = "▲"
    cells[pos(value)] = "●"
    return "".join(cells)


def _homed_text(flags: int):
    """Homing state of the telemetry's homed byte (bit 0/1 legs homed, bit 7 running)."""
    from rich.text import Text
    if flags & 0x80:
        return Text.assemble(("legs ", "dim"), ("homing", "bold yellow"))
    if flags & 0x03 == 0x03:
        return Text.assemble(("legs ", "dim"), ("homed", "green"))
    return Text.assemble(("legs ", "dim"), ("not homed: send home", "bold red"))


T_STATE_MAX_MS = 0xFFFF    # t_state_ms is a u16 on the wire: it saturates at 65.535 s


def _t_state(ms: int) -> str:
    return ">65.5 s" if ms >= T_STATE_MAX_MS else f"{ms / 1000:.2f} s"


def _scale(width: int, lo: float, hi: float, marks) -> str:
    """A label line under a gauge of ``width`` cells: each mark's text placed
    at its value's cell (ends flush with the gauge's ends)."""
    line = [" "] * width
    for v in marks:
        text = f"{v:g}"
        at = int(round((v - lo) / (hi - lo) * (width - 1)))
        at = min(max(0, at - len(text) // 2), width - len(text))
        line[at:at + len(text)] = text
    return "".join(line)


def _ticked_bar(value, lo, hi, width, ticks):
    cells = list(_bar(value, lo, hi, width))
    for v in ticks:
        k = int(round((v - lo) / (hi - lo) * (width - 1)))
        if cells[k] == "─":
            cells[k] = "┼" if v == 0 else "┬"
    return "".join(cells)


def _board_text(layout, ident):
    """What the board runs with, from its identify frame: brown-out
    detection (red when off: a sagging battery then runs the CPU out of
    spec) and the IMU's pacing (yellow once INT1 was found dead)."""
    from rich.text import Text

    from .framing import bod_text, imu_pacing_text
    bod = bod_text(layout, ident["bod"])
    pacing = imu_pacing_text(layout, ident.get("imu_pacing", 0))
    from .framing import params_source_text
    params = params_source_text(layout, ident["params"]) if "params" in ident else ""
    return Text.assemble(("board ", "dim"), (f"bod {bod}", "bold red" if bod == "off" else "green"), "  ",
                         (pacing, "bold yellow" if ident.get("imu_pacing") else ""), "  ",
                         (params, "bold yellow" if ident.get("params", 0) >= 2 else ""))


def _wifi_text(layout, wifi, ident):
    """The robot's WiFi link from its last wifi frame (else its identify);
    None on a board that never reported one (no NINA module)."""
    from rich.text import Text
    states = layout.get("wifi_states", ("off", "joining", "up", "lost"))
    if wifi is None:
        if not ident.get("wifi"):
            return None
        wifi = {"state": ident["wifi"], "rssi_dbm": ident.get("rssi_dbm", 0)}
    st = wifi["state"]
    name = states[st] if 0 <= st < len(states) else f"?{st}"
    parts = [("wifi ", "dim"), (name, {"up": "green", "joining": "yellow"}.get(name, "bold red"))]
    if name == "up":
        parts.append(f" {wifi['rssi_dbm']} dBm")
    if "refused_tag" in wifi:
        if wifi["refused_tag"] + wifi["refused_replay"]:
            parts += [("  refused ", "dim"),
                      (f"{wifi['refused_tag']} tag {wifi['refused_replay']} replay", "bold yellow")]
        if wifi["module_resets"]:
            parts += [("  module resets ", "dim"), (str(wifi["module_resets"]), "bold yellow")]
    return Text.assemble(*parts)


def render(mon, width: int = 80, height: int = 0) -> object:
    """The live view as a rich renderable, laid out for ``width`` columns
    (80 at least; also exported to docs/monitor.svg). ``height``: the
    terminal's rows; those the view leaves spare (one kept for a notice)
    hold the strip chart of theta_G and the legs (host/strip.py) when
    there are at least strip.MIN_ROWS of them: never at 80x24."""
    from rich.console import Group
    from rich.panel import Panel
    from rich.text import Text

    from .states import color_of, state_colors

    width = max(80, int(width))
    inner = width - 4                 # panel border and padding
    layout = mon.layout
    s = mon.session
    tel = s.telemetry
    st = s.decoder.stats
    fps, bps = mon.rates.rates()
    ident = s.identity or {}
    link_state = mon.link_state
    head = Text()
    head.append("walk2roll ", style="bold")
    port = str(mon.port)
    head.append((port if len(port) <= 30 else "…" + port[-29:]) + " ")
    # right after the port: the one part of the title that must never be cut off
    head.append(f"link {link_state}", style="green" if link_state == "up" else "bold red")
    head.append("  ")
    if ident:
        fw = ident.get("fw_version", 0)
        head.append(f"fw {fw >> 8}.{fw & 0xFF}  spec 0x{ident.get('spec_hash', 0):08x}  ")
        if "reset_cause" in ident:
            from .framing import reset_cause_text
            head.append(f"reset {reset_cause_text(layout, ident['reset_cause'])}  ")
    rows = []
    if link_state == "lost":
        rows.append(Text(f"{mon.lost_text()}  - the values below are the last received", style="bold red"))
    if mon.via is not None:
        rows.append(Text(f"viewer: {mon.via}", style="dim"))
    if tel is None:
        rows.append(Text("waiting for telemetry ...", style="dim"))
    else:
        modes, states, faults = layout["modes"], layout["states"], layout["faults"]
        colors = state_colors(states)
        name = lambda t, i: t[i] if 0 <= i < len(t) else f"?{i}"  # noqa: E731
        sname = name(states, tel["state"])
        rows.append(Text.assemble(
            ("mode ", "dim"), (name(modes, tel["mode"]), "bold cyan"),
            (" (req ", "dim"), name(modes, tel["req_mode"]), (")  ", "dim"),
            ("state ", "dim"), (f" {sname} ", f"bold white on {color_of(colors, sname)}"),
            (f" for {_t_state(tel['t_state_ms'])}  ", ""),
            ("fault ", "dim"), (name(faults, tel["fault"]), "green" if tel["fault"] == 0 else "bold red"),
            ("  t ", "dim"), f"{tel['t_ms'] / 1000:.2f} s"))
        if "homed" in tel:
            rows.append(_homed_text(tel["homed"]))
        wifi = _wifi_text(layout, s.wifi, ident)
        if "bod" in ident:
            board = _board_text(layout, ident)
            # the WiFi link on the board's line when it fits (80x24 has no spare row)
            if wifi is not None and board.cell_len + 2 + wifi.cell_len <= inner:
                board.append("  ")
                board.append_text(wifi)
                wifi = None
            rows.append(board)
        if wifi is not None and height and height > 24:
            rows.append(wifi)
        theta = tel["theta_cdeg"] / 100
        rows.append(Text.assemble(
            ("theta_G ", "bold"), (_dial(theta), "bold yellow"), f" {theta:8.2f}°   ",
            ("rate ", "dim"), f"{tel['omega_ddps'] / 10:7.1f} °/s   ", ("turns ", "dim"), str(tel["turns"]),
            ("   (forward roll: theta_G decreases)", "dim") if inner >= 90 else ""))
        gw = inner - 8                 # the gauge, with its axis label to the left
        ticks = (-180, -90, 0, 90, 180)
        rows.append(Text.assemble(("  (deg) ", "dim"), (_ticked_bar(theta, -180, 180, gw, ticks), "yellow")))
        rows.append(Text.assemble("        ", (_scale(gw, -180, 180, ticks), "dim")))
        # Leg lines: fixed columns, the two gauges share what is left.
        fixed = 33 + 10                 # leg angle target error, and the duty figure
        lw = (inner - fixed) * 2 // 3
        dw = inner - fixed - lw
        ranges = mon.leg_ranges
        lo0, hi0 = ranges.get("front", (-10.0, 45.0))
        legend = "● angle ▲ target" if lw >= 28 else "●angle ▲target"
        left, right = f"{lo0:g}°", f"{hi0:g}°"
        gap = lw - len(left) - len(right) - len(legend)
        head_bar = left + " " * (gap // 2) + legend + " " * (gap - gap // 2) + right
        duty_head = "-100%".ljust(dw - 4) + "100%"
        rows.append(Text(f"{'leg':<5} {'angle':>8} {'target':>8} {'error':>7}  {head_bar}"
                         f" {'duty':>7}  {duty_head}", style="bold"))
        for leg in ("front", "rear"):
            ang = tel[f"{leg}_cdeg"] / 100
            tgt = tel[f"{leg}_target_cdeg"] / 100
            duty = tel[f"{leg}_duty"] / 255
            lo, hi = ranges.get(leg, (-10.0, 45.0))
            rows.append(Text.assemble(
                (f"{leg:<5}", "bold"), f" {ang:7.2f}° {tgt:7.2f}° {ang - tgt:+6.2f}°  ",
                _bar(ang, lo, hi, lw, target=tgt), f" {duty * 100:+6.1f}%  ",
                (_bar(duty, -1, 1, dw, zero=0.0), "cyan")))
        loop_us = tel["max_loop_us"]
        # The HIL's virtual clock stands still while loop() runs, so it
        # reports 0; a real 16 MHz board never does. Identify cannot tell the
        # two apart, so say what a 0 means.
        loop_text = (f"max {loop_us} us" if loop_us else "max n/a (0 us: the HIL's clock stands still in loop())")
        rows.append(Text.assemble(("loop ", "dim"), loop_text, f"  overruns {tel['overruns']}"))
        ctr = "  ".join(f"{c} {tel['ctr_' + c]}" for c in layout["counters"])
        rows.append(Text.assemble(("counters ", "dim"), ctr))
    link_row = Text.assemble(("link ", "dim"), f"{fps:5.1f} frames/s {bps:5.0f} B/s  ",
                             ("reconnects ", "dim"), str(max(0, s.links - 1)),
                             ("  dropped on device ", "dim"), str(s.dropped_on_device()))
    if layout.get("link_timeout_s"):
        # the device stops when this monitor goes quiet that long (heartbeat_period)
        for word in ("  watchdog ", "  wd "):   # the short form on a narrow terminal
            wd = Text.assemble((word, "dim"), f"{layout['link_timeout_s']:g} s")
            if link_row.cell_len + wd.cell_len <= inner:
                link_row.append_text(wd)
                break
    rows.append(link_row)
    bad = lambda n: "bold red" if n else ""  # noqa: E731
    errs = [("CRC ", st.crc_errors, ""), ("lost ", st.lost, ""), ("skipped ", st.skipped, " B")]
    if tel is not None:
        errs += [("encoder ", tel["enc_errors"], ""), ("commands rejected ", mon.rejected(tel), "")]
    err_line = Text("errors", style="dim")
    for label, n, unit in errs:
        err_line.append("  " + label, style="dim")
        err_line.append(f"{n}{unit}", style=bad(n))
    rows.append(err_line)
    def fit(path, room):
        # a long path keeps its end (the file name) on the one line
        return path if len(path) <= room else "…" + path[-(room - 1):]
    mcap_path = getattr(mon, "mcap_path", None)
    udp = getattr(mon, "udp", None)
    if mon.csv_path or mon.raw_path or mcap_path or udp:
        log = Text("log ", style="dim")
        room = inner - 4
        first = mon.csv_path or mcap_path
        extra = [(w, str(p)) for w, p in (("mcap", mcap_path if mon.csv_path else None), ("raw", mon.raw_path),
                                          ("udp", udp.where if udp else None)) if p]
        if first:
            lead = f"{mon.rows_written} rows to "
            part = lead + fit(str(first), max(12, (room if not extra else room // (1 + len(extra))) - len(lead)))
            log.append(part, style="")
            room -= len(part)
        for k, (word, p) in enumerate(extra):
            share = room // (len(extra) - k)
            part = f"  {word} " + fit(p, max(12, share - len(word) - 3))
            log.append(part, style="")
            room -= len(part)
        rows.append(log)
    if mon.events:
        ev = [str(e) for e in mon.events]
        while ev and len("events: " + "  ".join(ev)) > inner:
            ev.pop(0)
        rows.append(Text("events: " + "  ".join(ev), style="dim"))
    for note in list(mon.notices)[-3:]:
        rows.append(Text(note, style="bold red" if "lost" in note else "green"))
    if mon.param_block:
        cells = [t for _, t in sorted(mon.param_block.items())]
        colw = max(len(c) for c in cells) + 2
        per = max(1, inner // colw)
        for i in range(0, len(cells), per):
            rows.append(Text("".join(c.ljust(colw) for c in cells[i:i + per]).rstrip()))
    trace = getattr(mon, "trace", None)
    if height and trace is not None and tel is not None:
        from . import strip
        bottom = 1 + (1 if mon.command is not None and mon.candidates else 0) \
            if (mon.command is not None or mon.keys_enabled) else 0
        rows += strip.rows(trace, inner, height - 2 - len(rows) - bottom - 1, mon.leg_ranges)
    if mon.command is not None:
        rows.append(Text.assemble((":", "bold"), mon.command, ("█", "dim")))
        if mon.candidates:
            rows.append(Text("  ".join(mon.candidates)[:inner], style="dim"))
    elif mon.keys_enabled:
        rows.append(Text("keys: w walk  r roll  s stop  c clear fault  : command  q quit" +
                         (f"    {mon.status}" if mon.status else ""), style="dim"))
    return Panel(Group(*rows), title=head, title_align="left", width=width)
