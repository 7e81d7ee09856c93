"""The guard language: parsing, typing, lowering to native integers."""
import pytest

from w2r.codegen import guards
from w2r.codegen.validate import make_signals

SIG = make_signals(None, None, ["rolls"], 40.0)
MODES = ["stop", "walk", "roll"]


def ev(text, **values):
    base = dict(theta_G=0, omega_G=0, front_deg=0, rear_deg=0, front_reached=False, rear_reached=False,
                t_state=0, mode=0, rolling_back=False, rolls=0)
    base.update(values)
    return guards.evaluate(guards.compile_guard(text, SIG, MODES).tree, base)


def test_units_are_lowered():
    c = guards.compile_guard("theta_G < -30.5 and t_state > 0.25", SIG, MODES)
    assert "s.theta_G < -3050L" in c.cxx and "s.t_state > 250L" in c.cxx
    # each signal's native unit: centidegrees (per second), ms, counts
    c = guards.compile_guard("abs(omega_G) < 20 and front_deg > 1.5 and rolls > 3", SIG, MODES)
    assert "2000L" in c.cxx and "s.leg_deg[0] > 150L" in c.cxx and "s.counters[0] > 3L" in c.cxx, c.cxx
    # the untethered program's clock, in ms
    from w2r.codegen.validate import program_signals
    c = guards.compile_guard("t_mode > 0.5", program_signals(["rolls"]), MODES)
    assert "s.t_mode > 500L" in c.cxx, c.cxx
    assert c.roundings == ()


def test_rounding_is_reported():
    c = guards.compile_guard("theta_G < -30.123", SIG, MODES)
    assert c.roundings == ((-30.123, -3012, "deg", 100),)


def test_literals_round_to_the_nearest_count_not_towards_zero():
    # -3012.6 and 250.6: truncation would give -3012 and 250
    c = guards.compile_guard("theta_G < -30.126 and 0.2506 < t_state", SIG, MODES)
    assert "s.theta_G < -3013L" in c.cxx and "251L < s.t_state" in c.cxx
    assert c.roundings == ((-30.126, -3013, "deg", 100), (0.2506, 251, "s", 1000))


def test_precedence_and_parentheses():
    assert ev("theta_G < 0 or theta_G > 10 and t_state > 1", theta_G=-100, t_state=0)
    assert not ev("(theta_G < 0 or theta_G > 10) and t_state > 1", theta_G=-100, t_state=0)
    assert ev("not rolling_back and abs(omega_G) < 5", omega_G=-400)
    assert not ev("not rolling_back and abs(omega_G) < 5", omega_G=-600)


def test_literal_on_the_left_and_modes():
    assert ev("-30 > theta_G", theta_G=-3001)
    assert not ev("-30 > theta_G", theta_G=-3000)
    assert ev("mode == roll", mode=2) and ev("walk != mode", mode=2)
    assert ev("rolls >= 3", rolls=3)


@pytest.mark.parametrize("text,fragment,offset", [
    ("theta_G <", "ended where a value was expected", 9),
    ("theta_G < -30 and", "ended where a value was expected", 17),
    ("theta_G << 3", "unexpected '<' where a value was expected", 9),
    ("theta_G < 3 $", "unexpected character '$'", 12),
    ("omega > 3", "unknown signal 'omega'", 0),
    ("mode < walk", "modes can only be compared with == or !=", 5),
    ("theta_G == walk", "'mode' can only be compared with a mode name", 8),
    ("1 < 2", "comparing two numbers is constant", 2),
    ("front_reached and 3", "joins conditions", 18),
    ("abs(front_reached) > 1", "abs() needs a numeric signal", 0),
    ("(theta_G < 3", "expected ')' but the guard ended", 12),
    ("(theta_G < 3 4", "expected ')' but found '4'", 13),
    ("theta_G < 3 4", "unexpected '4' after a complete expression", 12),
    ("theta_G < 3 \u00e9", "unexpected character U+00E9 in guard", 12),
    ("theta_G < - x", "'-' must be followed by a number", 12),
    ("abs(3) > 1", "abs() takes a signal name", 4),
    ("t_state < 1 and not 3", "'not' needs a condition, not a value", 16),
    ("not " * 16 + "true and " + "not " * 17 + "true", "nests parentheses and 'not' more than 16 deep", 137),
    ("(" * 17 + "true" + ")" * 17, "nests parentheses and 'not' more than 16 deep", 16),
    # a closed group gives back exactly its one level
    ("(true) and " + "(" * 17 + "true" + ")" * 17, "nests parentheses and 'not' more than 16 deep", 27),
    ("t_state > 1 t_state > 2", "unexpected 't_state' after a complete expression", 12),
    # inside the type, but to the nearest count the limit itself
    ("rolls < 32766.6", "at or beyond the limits of the firmware's int16_t 'rolls'", 8),
    ("rolls > -32767.6", "at or beyond the limits of the firmware's int16_t 'rolls'", 8),
    ("rolls < 32767", "at or beyond the limits of the firmware's int16_t 'rolls' (-32768 to 32767 count)", 8),
    ("rolls > -32768", "at or beyond the limits", 8),
    ("t_state < 2147483.647", f"int32_t 't_state' ({-2 ** 31 / 1000:g} to {(2 ** 31 - 1) / 1000:g} s)", 10),
    ("-2147483.648 < t_state", "at or beyond the limits", 0),
    ("__import__ > 1", "unknown signal '__import__'", 0),
    ("t_state > 1 and abs(omega) > 3", "unknown signal 'omega'; did you mean 'omega_G'?", 20),
    ("omega_G < omega_G", "comparing 'omega_G' with itself is constant", 8),
    ("abs(rolls) == abs(rolls)", "comparing 'rolls' with itself is constant", 11),
])
def test_errors_point_into_the_guard(text, fragment, offset):
    with pytest.raises(guards.GuardError) as exc:
        guards.compile_guard(text, SIG, MODES)
    assert fragment in exc.value.message
    assert exc.value.offset == offset


def test_the_deepest_and_the_widest_guards_that_compile():
    assert ev("(" * 16 + "t_state > 1" + ")" * 16, t_state=1001)
    assert ev("not " * 16 + "true")
    assert ev("rolls < 32766 and rolls > -32767", rolls=0)
    assert ev("t_state < 2147483.646 and -2147483.647 < t_state", t_state=0)
    assert ev("rolls < 32766.4 and rolls > -32767.4", rolls=32765)
    assert not ev("rolls < 32766.4 and rolls > -32767.4", rolls=32766)
    # sibling groups each nest one level: 17 of them are 1 deep, not 17
    assert ev(" and ".join(["(t_state > 1)"] * 17), t_state=1001)
    at_limit = "t_state > 1" + " " * (1000 - len("t_state > 1"))
    assert len(at_limit) == 1000 and ev(at_limit, t_state=1001)
    with pytest.raises(guards.GuardError, match="the guard has 1001 characters"):
        guards.compile_guard(at_limit + " ", SIG, MODES)
    with pytest.raises(guards.GuardError) as exc:
        guards.compile_guard("t_state > 1" * 100, SIG, MODES)
    assert exc.value.offset == 0 and "a guard is limited to 1000" in exc.value.message


@pytest.mark.parametrize("text", ["", "   ", None, 3])
def test_an_empty_or_non_string_guard_is_one_error(text):
    with pytest.raises(guards.GuardError) as exc:
        guards.compile_guard(text, SIG, MODES)
    assert exc.value.offset == 0 and exc.value.message == "a guard must be a non-empty expression string"


@pytest.mark.parametrize("text,reason", [
    ("theta_G < -180", "theta_G"), ("theta_G <= -180", None), ("theta_G <= -180.01", "theta_G"),
    ("theta_G > 180", "theta_G"), ("theta_G >= 180", None), ("-180 > theta_G", "theta_G"), ("-180 >= theta_G", None),
    ("abs(theta_G) < 0.01", None), ("abs(theta_G) <= 0", None), ("abs(theta_G) > 180", "abs(theta_G)"),
    ("abs(theta_G) < 0", "abs(theta_G)"),
    # one count past the bound, and one count inside it
    ("theta_G >= 180.01", "theta_G"), ("theta_G > 179.99", None), ("theta_G < -179.99", None),
    ("theta_G < front_deg", None), ("mode == walk", None),
    ("front_reached and theta_G < -100 and theta_G > 100", "theta_G"),
    ("theta_G > -100 and theta_G < 100", None),
])
def test_never_holds_at_the_range_boundaries(text, reason):
    # theta_G ranges over [-180, 180] deg: the bounds are inclusive, native
    got = guards.never_holds(guards.compile_guard(text, SIG, MODES).tree, SIG)
    if reason is None:
        assert got is None, got
    else:
        assert got and f"{reason} ranges over [" in got, got


@pytest.mark.parametrize("text,message", [
    ("front_reached and theta_G < -100 and theta_G > 100",
     "the conditions on theta_G cannot all hold (theta_G ranges over [-180, 180] deg)"),
    ("abs(theta_G) > 100 and abs(theta_G) < 50",
     "the conditions on abs(theta_G) cannot all hold (abs(theta_G) ranges over [0, 180] deg)"),
    ("mode == walk and mode == roll", "mode cannot equal two different values at once"),
    ("theta_G == front_deg", None),     # two signals: no range to hold it against
    ("rolls > 5 and rolls < 3", "the conditions on rolls cannot all hold (rolls ranges over [-32768, 32767] count)"),
])
def test_never_holds_names_the_signal_whose_conditions_conflict(text, message):
    assert guards.never_holds(guards.compile_guard(text, SIG, MODES).tree, SIG) == message


@pytest.mark.parametrize("text,reason", [
    # t_state ranges over [0, inf] s, theta_G over [-180, 180] deg (x100
    # native): each comparison at its bound, one native count either side
    ("t_state >= 0", "t_state ranges over [0, inf] s, all of it >= 0"),
    ("t_state >= -1", "t_state ranges over [0, inf] s, all of it >= -1"),
    ("-1 < t_state", "t_state ranges over [0, inf] s, all of it > -1"),
    ("t_state > 0", None),
    ("theta_G <= 180", "theta_G ranges over [-180, 180] deg, all of it <= 180"),
    ("theta_G < 180", None),
    ("theta_G < 180.01", "theta_G ranges over [-180, 180] deg, all of it < 180.01"),
    ("theta_G >= -180", "theta_G ranges over [-180, 180] deg, all of it >= -180"),
    ("theta_G > -100", None),
    ("theta_G > -1", None),
    ("abs(theta_G) >= 0", "abs(theta_G) ranges over [0, 180] deg, all of it >= 0"),
    ("abs(theta_G) > 0", None),
    ("abs(theta_G) <= 180", "abs(theta_G) ranges over [0, 180] deg, all of it <= 180"),
    ("true", "it is the constant true"),
    ("false", None),
    ("t_state >= 0 or theta_G > 10", "t_state ranges over [0, inf] s, all of it >= 0"),
    ("theta_G > 10 or t_state >= 0", "t_state ranges over [0, inf] s, all of it >= 0"),
    ("t_state >= 0 and theta_G > 10", None),
    ("t_state >= 0 and theta_G <= 180",
     "t_state ranges over [0, inf] s, all of it >= 0; theta_G ranges over [-180, 180] deg, all of it <= 180"),
    ("theta_G < front_deg", None), ("mode == walk", None), ("rolling_back", None),
])
def test_always_holds_at_the_range_boundaries(text, reason):
    # the error that a guard leading back to its own state, or ahead of
    # others, always holds (validate.py) says why in these words
    assert guards.always_holds(guards.compile_guard(text, SIG, MODES).tree, SIG) == reason


def test_always_holds_of_a_name_that_is_no_signal_is_none():
    # validation reports the unknown name; this check must not trip on it
    assert guards.always_holds(guards.parse("nosuch >= 0"), SIG) is None
