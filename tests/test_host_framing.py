"""Frame decoder: CRC definition, round trips, resynchronisation, fuzz."""
import os
import random
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from w2r.codegen import load_spec
from w2r.codegen.protocol import crc16 as crc16_bitwise
from w2r.codegen.protocol import layout_dict
from w2r.host import framing
from w2r.host.framing import (Encoder, FrameDecoder, bod_text, encode_frame, format_frame, imu_pacing_text,
                              params_source_text, reset_cause_text, unpack)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LAYOUT = layout_dict(load_spec(os.path.join(ROOT, "gait.yaml")))


def tel_values(k, rnd):
    n = len(LAYOUT["messages"]["telemetry"]["fields"])
    vals = [k * 10, 2, 2, 4, 0, k % 60000] + [rnd.randint(-30000, 30000) for _ in range(15)]
    vals += [rnd.randint(0, 65535) for _ in range(5)]
    vals += [rnd.randint(0, 3)]  # homed
    vals += [rnd.randint(-100, 100) for _ in range(n - len(vals))]
    return vals


def make_frames(n, seed=0):
    rnd = random.Random(seed)
    enc = Encoder(LAYOUT)
    out = []
    for k in range(n):
        r = rnd.random()
        if r < 0.8:
            out.append(enc.encode("telemetry", *tel_values(k, rnd)))
        elif r < 0.9:
            out.append(enc.encode("event", k, 4, 5, 2, rnd.randint(-18000, 18000)))
        elif r < 0.95:
            out.append(enc.encode("ack", 0x81, k & 0xFF, rnd.randint(0, 6)))
        else:
            out.append(enc.encode("param", rnd.randint(0, 10), 0, rnd.uniform(-1, 1)))
    return out


def decode_all(data, chunk=None):
    dec = FrameDecoder(LAYOUT)
    frames = []
    if chunk is None:
        frames += dec.feed(data)
    else:
        i = 0
        rnd = random.Random(len(data))
        while i < len(data):
            n = rnd.randint(1, chunk)
            frames += dec.feed(data[i:i + n])
            i += n
    return frames, dec


def wire(frame):
    return encode_frame(frame.type, frame.seq, frame.payload)


def test_the_bitwise_reference_is_ccitt_false():
    assert crc16_bitwise(b"123456789") == 0x29B1       # the catalogue check value


def _frame_with_crc(msg_id, seq, payload, crc):
    return b"\xa5" + bytes((len(payload), msg_id, seq)) + payload + struct.pack("<H", crc)


@settings(max_examples=150, deadline=None)
@given(name=st.sampled_from(sorted(LAYOUT["messages"])), seq=st.integers(0, 255), data=st.data())
def test_encoder_and_decoder_crc_is_the_bitwise_definition(name, seq, data):
    """The CRC that encode_frame appends (Encoder.encode's frames are its), and the one FrameDecoder checks, is
    CRC-16/CCITT-FALSE over LEN..payload, little-endian: a frame carrying the
    bitwise definition's CRC decodes, and one wrong bit of it does not."""
    spec = LAYOUT["messages"][name]
    payload = data.draw(st.binary(min_size=struct.calcsize(spec["format"]),
                                  max_size=struct.calcsize(spec["format"])))
    body = bytes((len(payload), spec["id"], seq)) + payload
    good = _frame_with_crc(spec["id"], seq, payload, crc16_bitwise(body))
    assert encode_frame(spec["id"], seq, payload) == good
    dec = FrameDecoder(LAYOUT)
    got = dec.feed(good)
    assert [(f.seq, bytes(f.payload)) for f in got] == [(seq, payload)] and dec.stats.crc_errors == 0
    bit = data.draw(st.integers(0, 15))
    bad = good[:-2] + struct.pack("<H", crc16_bitwise(body) ^ (1 << bit))
    dec = FrameDecoder(LAYOUT)
    # the bad frame is rejected; an 0xA5 inside its payload is then tried as
    # a start byte of its own (the decoder's resync), which may count more
    assert dec.feed(bad) == []
    assert dec.stats.crc_errors == 1 if 0xA5 not in bad[1:] else dec.stats.crc_errors >= 1


def test_round_trip_every_device_message():
    frames = make_frames(500)
    got, dec = decode_all(b"".join(frames))
    assert [wire(f) for f in got] == frames
    assert dec.stats.crc_errors == 0 and dec.stats.lost == 0 and dec.stats.skipped == 0
    assert dec.stats.frames == len(frames) and dec.stats.bytes == sum(map(len, frames)) and dec.pending() == 0
    assert {f.name for f in got} == {"telemetry", "event", "ack", "param"}
    for f in got:
        line = format_frame(f, LAYOUT)
        assert line.split()[0] in ("tel", "evt", "ack", "param") and "\n" not in line


def _frame(name, *values, seq=0):
    got, _ = decode_all(Encoder(LAYOUT, seq=seq).encode(name, *values))
    assert len(got) == 1
    return got[0]


TEL = dict(t_ms=12345, mode=2, req_mode=1, state=4, fault=3, t_state_ms=1500, theta_cdeg=-4521, turns=-3,
           omega_ddps=-1234, front_cdeg=1234, rear_cdeg=-777, front_target_cdeg=2000, rear_target_cdeg=-1500,
           front_duty=128, rear_duty=-64, ax=1, ay=2, az=3, gx=4, gy=5, gz=6, max_loop_us=321, overruns=2,
           dropped=1, rx_errors=0, enc_errors=0, homed=3, ctr_rolls=7, ctr_recoveries=-2, ctr_steps=40)


@pytest.mark.parametrize("name,values,seq,line", [
    # every scaled field at a value whose digits show its divisor; names by index
    ("telemetry", TEL, 9,
     "tel seq=9 t=12.345 mode=roll req=walk state=R1 t_state=1.500 theta=-45.21 turns=-3 omega=-123.4 "
     "front=12.34/20.00 rear=-7.77/-15.00 duty=0.5020/-0.2510 fault=stall_front loop_us=321 overruns=2 "
     "dropped=1 rolls=7 recoveries=-2 steps=40"),
    # an index one past its table is shown as a number, not taken as a name
    ("telemetry", dict(TEL, mode=3, req_mode=0, state=11, fault=7), 10,
     "tel seq=10 t=12.345 mode=?3 req=stop state=?11 t_state=1.500 theta=-45.21 turns=-3 omega=-123.4 "
     "front=12.34/20.00 rear=-7.77/-15.00 duty=0.5020/-0.2510 fault=?7 loop_us=321 overruns=2 "
     "dropped=1 rolls=7 recoveries=-2 steps=40"),
    ("event", dict(t_ms=500, from_state=1, to_state=4, req_mode=2, theta_cdeg=9050), 3,
     "evt seq=3 t=0.500 S1->R1 req=roll theta=90.50"),
    ("ack", dict(cmd_type=0x81, cmd_seq=7, status=3), 4, "ack seq=4 cmd=set_mode cmd_seq=7 status=out_of_range"),
    ("ack", dict(cmd_type=0x99, cmd_seq=0, status=len(LAYOUT["ack_status"])), 4,
     f"ack seq=4 cmd=?153 cmd_seq=0 status=?{len(LAYOUT['ack_status'])}"),
    ("param", dict(param=1, status=0, value=0.25), 5, "param seq=5 pid.front.ki=0.25 status=ok"),
    ("param", dict(param=250, status=4, value=-1.5), 5, "param seq=5 ?250=-1.5 status=unknown_param"),
    ("identify", dict(fw_version=0x0103, protocol_version=3, spec_hash=0xDEADBEEF, telemetry_hz=50, inner_hz=1000,
                      outer_hz=100, reset_cause=2 | 8, homed=1, bod=(2 << 5) | (2 << 2), imu_pacing=1, params=1,
                      wifi=2, rssi_dbm=-61), 6,
     "identify seq=6 fw=1.3 protocol=3 spec_hash=0xdeadbeef telemetry_hz=50 inner_hz=1000 outer_hz=100 "
     "reset=brown_out+watchdog bod=2.6V sampled imu_pacing=polling params=eeprom wifi=up rssi=-61"),
    ("wifi", dict(state=3, rssi_dbm=0, refused_tag=2, refused_replay=1, module_resets=0), 7,
     "wifi seq=7 state=lost rssi=0 refused_tag=2 refused_replay=1 module_resets=0"),
    ("set_mode", dict(mode=1), 2, "set_mode seq=2 mode=1"),
    ("heartbeat", {}, 200, "heartbeat seq=200"),
])
def test_format_frame_line(name, values, seq, line):
    msg = LAYOUT["messages"][name]
    assert sorted(values) == sorted(f[0] for f in msg["fields"]), "every field given"
    args = [values[f[0]] for f in msg["fields"]]
    assert format_frame(_frame(name, *args, seq=seq), LAYOUT) == line


@pytest.mark.parametrize("bodcfg,text", [
    (0, "off"), ((7 << 5) | (1 << 2), "4.3V"), ((0 << 5) | (3 << 2), "1.8V enabled_wake_halt"),
    ((3 << 5) | (1 << 2), "level 3"), ((2 << 5) | (0 << 2) | 3, "off"),
])
def test_bod_text(bodcfg, text):
    assert bod_text(LAYOUT, bodcfg) == text
    assert bod_text({}, bodcfg) == f"0x{bodcfg:02x}"


def test_imu_pacing_and_reset_cause_text():
    assert [imu_pacing_text(LAYOUT, p) for p in (0, 1, 2, -1)] == [
        "imu int1", "imu int1 dead, polling", "imu ?2", "imu ?-1"]
    assert imu_pacing_text({}, 0) == "imu ?0"
    assert [reset_cause_text(LAYOUT, f) for f in (0, 1, 1 | 8 | 32, 16, 64)] == [
        "unknown", "power_on", "power_on+watchdog+updi", "software", "0x40"]


def test_params_source_text_at_both_ends_of_the_table():
    # the identify frame's params byte: each known source by its words, one
    # past either end of the layout's table by its number
    assert [params_source_text(LAYOUT, k) for k in (-1, 0, 1, 2, 3, 4)] == [
        "params source -1", "params from spec", "params from eeprom",
        "a saved set was ignored: it was saved by firmware built from another spec",
        "a saved set was ignored: its CRC does not match", "params source 4"]
    assert params_source_text({}, 0) == "params source 0"


def _event(seq=0):
    return Encoder(LAYOUT, seq=seq).encode("event", 500, 1, 4, 2, 9050)


@pytest.mark.parametrize("prefix", [
    b"\xa5",                                # a stray SYNC right before the frame's own
    b"\x00\xa5\x07",                        # one with an implausible LEN
    b"\xa5\x09\x7e\x00" + b"\x00" * 11,     # a type the layout does not have
])
def test_a_frame_right_after_a_false_start_is_found(prefix):
    frame = _event()
    got, dec = decode_all(prefix + frame + frame)
    assert [wire(f) for f in got] == [frame, frame]
    assert dec.stats.skipped == len(prefix) and dec.stats.crc_errors == 0 and dec.stats.frames == 2


@pytest.mark.parametrize("payload", [b"", b"\x01"])
def test_a_well_formed_frame_of_an_unknown_type_is_garbage(payload):
    # a valid CRC, but TYPE 0x7e is no message of the layout (of any length)
    unknown = encode_frame(0x7E, 0, payload)
    got, dec = decode_all(unknown + _event())
    assert [f.name for f in got] == ["event"]
    assert dec.stats.skipped == len(unknown) and dec.stats.crc_errors == 0


def test_a_whole_header_that_is_implausible_is_not_held_back():
    dec = FrameDecoder(LAYOUT)
    tel = LAYOUT["messages"]["telemetry"]["id"]
    assert dec.feed(bytes((0xA5, 7, tel, 0))) == []      # telemetry is not 7 bytes long
    assert dec.pending() == 0 and dec.stats.skipped == 4
    frame = _event()
    assert dec.feed(frame[:4]) == [] and dec.pending() == 4 and dec.stats.skipped == 4  # plausible: wait


def test_reset_seq_drops_the_held_back_partial_frame():
    dec = FrameDecoder(LAYOUT)
    frame = _event(seq=10)
    assert dec.feed(frame[:5]) == [] and dec.pending() == 5 and dec.stats.skipped == 0
    dec.reset_seq()
    assert dec.pending() == 0 and dec.stats.skipped == 5
    dec.reset_seq()     # nothing held: nothing more skipped
    assert dec.stats.skipped == 5
    # the device restarted: seq 3 after seq 10 is no loss
    assert [f.seq for f in dec.feed(frame)] == [10]
    dec.reset_seq()
    assert [f.seq for f in dec.feed(_event(seq=3))] == [3] and dec.stats.lost == 0


def test_encoder_by_keyword_and_the_crc_wrapper():
    enc = Encoder(LAYOUT, seq=7)
    assert enc.encode("ack", cmd_seq=2, status=3, cmd_type=0x81) == encode_frame(4, 7, bytes((0x81, 2, 3)))
    assert enc.encode("ack", 0x81, status=3, cmd_seq=2) == encode_frame(4, 8, bytes((0x81, 2, 3)))
    assert framing.crc16(b"123456789") == 0x29B1 == crc16_bitwise(b"123456789")
    assert framing.crc16(b"9", framing.crc16(b"12345678")) == 0x29B1


def test_split_takes_one_message_as_seqs_and_payloads():
    frames = make_frames(300, seed=4)
    tel_id = LAYOUT["messages"]["telemetry"]["id"]
    whole, _ = decode_all(b"".join(frames))
    dec = FrameDecoder(LAYOUT)
    seqs, payloads = [], []
    rest, blob = [], b"".join(frames)
    for k in range(0, len(blob), 97):     # chunks that end mid-frame
        rest += dec.feed(blob[k:k + 97], split=(tel_id, seqs, payloads))
    assert seqs == [f.seq for f in whole if f.type == tel_id] and len(seqs) > 200
    assert payloads == [f.payload for f in whole if f.type == tel_id]
    assert rest == [f for f in whole if f.type != tel_id] and len(rest) > 20
    assert dec.stats.frames == len(frames) and dec.stats.skipped == 0


@pytest.mark.parametrize("kind", [bytes, bytearray, memoryview])
def test_any_bytes_like_input_gives_bytes_payloads(kind):
    frame = _event()
    got = FrameDecoder(LAYOUT).feed(kind(frame + frame))
    assert [wire(f) for f in got] == [frame, frame]
    assert all(type(f.payload) is bytes for f in got)


def test_encoder_numbering_and_the_largest_payload():
    enc = Encoder(LAYOUT)
    assert [FrameDecoder(LAYOUT).feed(enc.encode("heartbeat"))[0].seq for _ in range(3)] == [0, 1, 2]
    assert Encoder(LAYOUT, seq=255).encode("heartbeat")[3] == 255
    assert len(encode_frame(1, 0, b"x" * 255)) == 255 + 6


def test_chunking_does_not_change_the_result():
    data = b"".join(make_frames(300, seed=5))
    whole, _ = decode_all(data)
    for chunk in (1, 2, 7, 61, 62, 63, 500):
        parts, _ = decode_all(data, chunk)
        assert parts == whole


def test_seq_gaps_count_lost_frames():
    frames = make_frames(100)
    kept = [f for i, f in enumerate(frames) if i % 10 != 3]
    got, dec = decode_all(b"".join(kept))
    assert len(got) == 90 and dec.stats.lost == 10
    dec.reset_seq()      # a restarted device begins at 0 again: no loss
    dec.feed(b"".join(make_frames(5)))
    assert dec.stats.lost == 10


def test_bulk_random_bytes_never_raise():
    rnd = random.Random(20240601)
    data = bytes(rnd.getrandbits(8) for _ in range(1_000_000))
    dec = FrameDecoder(LAYOUT)
    n = 0
    for i in range(0, len(data), 4093):
        n += len(dec.feed(data[i:i + 4093]))
    # A random frame needs a sync, a plausible type/length and a CRC match.
    assert n <= 2
    assert dec.stats.bytes == len(data)


def test_bulk_bit_flips_recover_every_untouched_frame():
    rnd = random.Random(99)
    frames = make_frames(20000, seed=9)
    damaged = set()
    stream = bytearray()
    # The last frames stay clean: a loss is only visible from the next SEQ.
    for i, f in enumerate(frames):
        b = bytearray(f)
        if i < len(frames) - 5 and rnd.random() < 0.05:
            for _ in range(rnd.randint(1, 3)):
                b[rnd.randrange(len(b))] ^= 1 << rnd.randrange(8)
            damaged.add(i)
        if i < len(frames) - 5 and rnd.random() < 0.02:
            # garbage between frames, sometimes full of sync bytes
            stream += bytes(rnd.choice((0xA5, rnd.randrange(256))) for _ in range(rnd.randint(1, 90)))
        stream += b
    got, dec = decode_all(bytes(stream), chunk=700)
    good = [f for i, f in enumerate(frames) if i not in damaged]
    # Every untouched frame, in order. A damaged frame's bytes can hold a
    # spurious frame whose CRC-16 happens to check (about 1 in 65536 per
    # candidate position): allowed, a few, never in place of a good one.
    wires = [wire(f) for f in got]
    it = iter(wires)
    assert all(any(w == g for w in it) for g in good), "an untouched frame was lost"
    extra = len(wires) - len(good)
    assert 0 <= extra <= 3
    assert len(damaged) - extra <= dec.stats.lost <= len(damaged) + extra
    assert 0 < dec.stats.crc_errors <= len(damaged) + 200


frame_lists = st.lists(st.integers(0, 2**31), min_size=1, max_size=12)


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(seeds=frame_lists, garbage=st.lists(st.binary(max_size=80), min_size=1, max_size=12),
       chunk=st.integers(1, 200))
def test_every_frame_after_garbage_is_recovered(seeds, garbage, chunk):
    frames = []
    stream = b""
    enc = Encoder(LAYOUT)
    for i, s in enumerate(seeds):
        f = enc.encode("telemetry", *tel_values(i, random.Random(s)))
        g = garbage[i % len(garbage)]
        stream += g + f
        frames.append(f)
    got, dec = decode_all(stream, chunk)
    assert [wire(f) for f in got] == frames


@settings(max_examples=200, deadline=None)
@given(st.binary(min_size=0, max_size=3000), st.integers(1, 300))
def test_arbitrary_bytes_never_raise(data, chunk):
    dec = FrameDecoder(LAYOUT)
    for i in range(0, len(data), chunk):
        for f in dec.feed(data[i:i + chunk]):
            format_frame(f, LAYOUT)
    assert dec.pending() <= 62


def test_encoder_and_unpack_agree():
    enc = Encoder(LAYOUT, seq=250)
    blob = b"".join(enc.encode("ack", 0x82, s, 3) for s in range(10))
    got, dec = decode_all(blob)
    assert [f.seq for f in got] == [(250 + i) & 0xFF for i in range(10)]
    assert unpack(got[0], LAYOUT) == {"cmd_type": 0x82, "cmd_seq": 0, "status": 3}
    assert dec.values(got[0]) == unpack(got[0], LAYOUT)
    assert "status=out_of_range" in format_frame(got[0], LAYOUT)


def test_oversized_payload_refused():
    with pytest.raises(ValueError):
        encode_frame(1, 0, b"x" * 256)
    assert struct.unpack("<H", encode_frame(1, 0)[-2:])[0] == crc16_bitwise(bytes((0, 1, 0)))
