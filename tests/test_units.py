"""benchtool/units.py's parse_quantity, and the command-line and parts-file parsers built on it: the spellings
each accepts and refuses, and the one line each refusal prints (exit 2)."""

from __future__ import annotations

import pytest

from benchtool.cli import calibrate, report, scale_cal
from benchtool.cli.common import UsageError
from benchtool.records.parts_file import parse_quantity as parts_quantity
from benchtool.units import (
    DURATION_TO_S,
    FORCE_TO_N,
    GRAM_FORCE_N,
    MASS_TO_G,
    STAND_FORCE_TO_N,
    QuantityError,
    parse_quantity,
    split_quantity,
)


@pytest.mark.parametrize("text,expected", [
    ("2", 2.0), ("2s", 2.0), (" 2 s ", 2.0), ("500ms", 0.5), ("0.5 min", 30.0), (".5", 0.5), ("1e3ms", 1.0),
    ("1E-3 s", 1e-3), ("\t2\n", 2.0),
])
def test_durations_accepted(text, expected):
    assert parse_quantity(text, DURATION_TO_S, default="s") == pytest.approx(expected)
    assert report.parse_duration_s(text) == pytest.approx(expected)
    assert calibrate.parse_duration(text, "--dwell") == pytest.approx(expected)


@pytest.mark.parametrize("text", ["", "s", "5.", "5.s", "-2s", "+2s", "2S", "2 sec", "2m", "2 m s", "nan",
                                  "inf", "1_000", "1,5s", "0x10", "2us", "5e"])
def test_durations_refused(text):
    with pytest.raises(QuantityError):
        parse_quantity(text, DURATION_TO_S, default="s")
    with pytest.raises(UsageError, match=r"^--window .*: expected a duration such as 5s or 500ms$"):
        report.parse_duration_s(text)
    with pytest.raises(UsageError, match=r"^--dwell: .* is not a duration \(e\.g\. 2s, 500ms\)$"):
        calibrate.parse_duration(text, "--dwell")


def test_duration_limits_worded_by_each_verb():
    with pytest.raises(UsageError, match=r"^--window '0s': must be positive$"):
        report.parse_duration_s("0s")
    assert report.parse_duration_s("1e999s") == float("inf")  # as before: an infinite window is all of it
    with pytest.raises(UsageError, match=r"^--dwell: '0' must be a positive, finite duration$"):
        calibrate.parse_duration("0", "--dwell")
    with pytest.raises(UsageError, match=r"^--dwell: '1e999s' must be a positive, finite duration$"):
        calibrate.parse_duration("1e999s", "--dwell")
    assert calibrate.parse_duration("0", "--x", zero_ok=True) == 0.0
    with pytest.raises(UsageError, match=r"is shorter than 0.2 s"):
        calibrate.parse_duration("100ms", "--settle-window", min_s=0.2)


@pytest.mark.parametrize("text,expected", [
    ("0.02N", 0.02), ("0.02", 0.02), ("2g", 2 * GRAM_FORCE_N), ("2 gf", 2 * GRAM_FORCE_N),
    ("0.002kgf", 0.002 * FORCE_TO_N["kgf"])])
def test_settle_thresholds(text, expected):
    assert calibrate.parse_settle(text) == pytest.approx(expected)


@pytest.mark.parametrize("text", ["2kg", "2 n", "2mN", "-1N", "two"])
def test_settle_refused(text):
    with pytest.raises(UsageError, match=r"^--settle: .* is neither 'auto' nor a threshold like 0.02N or 2g"):
        calibrate.parse_settle(text)
    assert calibrate.parse_settle("auto") is None
    with pytest.raises(UsageError, match=r"must be a positive, finite threshold"):
        calibrate.parse_settle("0g")


@pytest.mark.parametrize("text,expected", [
    ("500", 500.0), ("500g", 500.0), ("0.5kg", 500.0), ("250 mg", 0.25), ("1lb", 453.59237),
    ("1 oz", 28.349523125), ("1e-322mg", 0.0)])  # as before: the number written is positive (grams underflow)
def test_masses(text, expected):
    assert scale_cal.parse_mass_g(text) == pytest.approx(expected)


@pytest.mark.parametrize("text", ["0g", "0", "-5g", "5 kgf", "5G", "1e400g", "", "g"])
def test_masses_refused(text):
    with pytest.raises(UsageError, match=r"^--mass: .* is not a positive mass \(e\.g\. 500g, 0\.5kg\)$"):
        scale_cal.parse_mass_g(text)


def test_parts_file_quantities_take_a_sign_and_need_a_unit():
    assert parts_quantity("1.2kg", "mass") == pytest.approx(1.2)
    assert parts_quantity("-5. mm", "length") == pytest.approx(-0.005)
    assert parts_quantity("+90deg", "angle") == pytest.approx(1.5707963, rel=1e-6)
    with pytest.raises(ValueError, match=r"^'1.2' is not a number with a unit \(e\.g\. 1.2kg\)$"):
        parts_quantity("1.2", "mass")
    with pytest.raises(ValueError, match=r"^'1.2m': unit 'm' is not a mass \(use kg, g\)$"):
        parts_quantity("1.2m", "mass")


def test_split_quantity_says_which_unit_is_unknown():
    assert split_quantity("3 oz", MASS_TO_G) == (3.0, "oz")
    with pytest.raises(QuantityError) as exc:
        split_quantity("3 st", MASS_TO_G)
    assert exc.value.unit == "st"
    with pytest.raises(QuantityError) as exc:
        split_quantity("3", MASS_TO_G)  # no default: a unit is required
    assert exc.value.unit is None


def test_stand_force_units_keep_their_order():
    """The thrust table's messages list them in this order (N|kgf|kg|gf|g|lbf|mN)."""
    assert list(STAND_FORCE_TO_N) == ["N", "kgf", "kg", "gf", "g", "lbf", "mN"]
    assert STAND_FORCE_TO_N["lbf"] == pytest.approx(0.45359237 * FORCE_TO_N["kgf"], rel=1e-15)


@pytest.mark.parametrize("argv,needle", [
    (["report", "x.tlog", "--out", "{tmp}", "--window", "5 sec"], "--window '5 sec': expected a duration"),
    (["scale-cal", "--scale", "/dev/null", "--scale-protocol", "mt-sics", "--mass", "5 kgf"],
     "--mass: '5 kgf'"),
])
def test_refusals_are_one_line_and_exit_2(argv, needle, tmp_path, capsys):
    from benchtool.cli import main

    rc = main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and len(err.strip().splitlines()) == 1, err
