"""Parts files: the unit scheme, and bad files naming the part and the field (exit 2 on the CLI)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchtool.cli.inertia import main
from benchtool.model.inertia import mass_properties
from benchtool.records.parts_file import PartsFileError, load_parts, load_pendulum, parse_quantity

REPO = Path(__file__).resolve().parents[2]

GOOD = """
name = "two"
[[part]]
name = "hub"
shape = "cylinder"
mass_g = 100
radius_mm = 20
length_cm = 3
position_m = [0, 0, 0.01]
tolerance = { mass_g = 2 }

[[part]]
name = "tip"
shape = "point"
mass_kg = 0.05
positions_mm = [[200, 0, 0], [-200, 0, 0]]
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "parts.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_units_in_the_key_names(tmp_path):
    pf = load_parts(_write(tmp_path, GOOD))
    hub, tip = pf.parts
    assert hub.mass_kg == pytest.approx(0.1)
    assert hub.dims_m == pytest.approx({"radius": 0.02, "length": 0.03})
    assert hub.tolerance.mass_kg == pytest.approx(0.002)
    assert tip.positions_m == ((0.2, 0.0, 0.0), (-0.2, 0.0, 0.0))
    mp = mass_properties(pf.parts)
    # hub's own Jz M R^2/2 plus the tips' 2 m r^2 (the hub sits on the axis)
    assert mp.inertia_kg_m2[2, 2] == pytest.approx(0.1 * 0.02**2 / 2 + 2 * 0.05 * 0.2**2)


@pytest.mark.parametrize("change,part,field", [
    (("mass_g = 100", "mass = 100"), "hub", "mass"),  # no unit
    (("mass_g = 100", "mass_g = 100\nmass_kg = 0.1"), "hub", "mass_g"),  # two units (both named)
    (("mass_g = 100", "mass_g = -3"), "hub", "mass_g"),
    (("radius_mm = 20", "raduis_mm = 20"), "hub", "radius"),  # a typo: the radius is missing
    (("length_cm = 3", "length_cm = 3\ncolour = \"red\""), "hub", "colour"),
    (('shape = "cylinder"', 'shape = "sphere"'), "hub", "shape"),
    (("position_m = [0, 0, 0.01]", "position_m = [0, 0]"), "hub", "position_m"),
    (("positions_mm = [[200, 0, 0], [-200, 0, 0]]", "positions_mm = [[200, 0, 0], [-200, 0]]"), "tip",
     "positions_mm[1]"),
    (("positions_mm = [[200, 0, 0], [-200, 0, 0]]",
      "positions_mm = [[200, 0, 0]]\npattern = { count = 2, radius_m = 0.2 }"), "tip", "pattern"),
    (("tolerance = { mass_g = 2 }", "tolerance = { mass_g = 2, colour_mm = 1 }"), "hub", "colour_mm"),
    (("mass_kg = 0.05", "mass_kg = \"50 g\""), "tip", "mass_kg"),
])
def test_bad_parts_name_the_part_and_field(tmp_path, change, part, field):
    path = _write(tmp_path, GOOD.replace(*change))
    with pytest.raises(PartsFileError) as err:
        load_parts(path)
    msg = str(err.value)
    assert f"part '{part}'" in msg and f"field '{field}'" in msg, msg


def test_bad_pattern_count_and_missing_name(tmp_path):
    with pytest.raises(PartsFileError, match=r"part 'tip' \(#2\): field 'pattern': field 'count'"):
        load_parts(_write(tmp_path, GOOD.replace("positions_mm = [[200, 0, 0], [-200, 0, 0]]",
                                                 "pattern = { count = 0, radius_m = 0.2 }")))
    with pytest.raises(PartsFileError, match=r"part #1: field 'name'"):
        load_parts(_write(tmp_path, GOOD.replace('name = "hub"', "")))


def test_cli_bad_parts_file_is_one_line_and_exit_2(tmp_path):
    path = _write(tmp_path, GOOD.replace("radius_mm = 20", "radius_mm = 0"))
    proc = subprocess.run([sys.executable, "-m", "benchtool", "inertia", str(path)], capture_output=True,
                          text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "part 'hub' (#1): field 'radius_mm'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_cli_not_toml_and_missing_file_exit_2(tmp_path, capsys):
    assert main([str(_write(tmp_path, "[[part]\nname="))]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert main([str(tmp_path / "nope.toml")]) == 2
    assert main([]) == 2


def test_cli_json_for_the_thesis_quad(capsys):
    assert main([str(REPO / "calibrations" / "thesis-quad.toml"), "--json", "--uncertainty", "montecarlo",
                 "--samples", "200", "--seed", "1"]) == 0
    doc = json.loads(capsys.readouterr().out)
    J = np.array(doc["inertia_kg_m2"])
    assert J.shape == (3, 3)
    assert 0.013 <= J[0, 0] <= 0.016 and 0.025 <= J[2, 2] <= 0.028
    assert doc["mass_kg"] == pytest.approx(0.802)
    assert doc["principal_kg_m2"] == pytest.approx(sorted(np.diag(J)))
    assert doc["uncertainty"]["method"] == "montecarlo" and doc["uncertainty"]["seed"] == 1
    assert doc["provenance"]["schema"] == "benchtool/inertia-parts"
    assert {c["name"] for c in doc["contributions"]} == {"motor", "propeller", "central box", "arm"}


def test_cli_pendulum_flags_and_file(tmp_path, capsys):
    assert main(["--pendulum", "bifilar", "--mass", "1.2kg", "--length", "1.0m", "--spacing", "400mm",
                 "--periods", "2.0,2.0", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["J_kg_m2"] == pytest.approx(0.047694, abs=1e-6)
    f = tmp_path / "p.toml"
    f.write_text('kind = "trifilar"\nmass_kg = 2\nlength_m = 0.8\nspacing_m = 0.15\n'
                 "timings_s = [15.0, 15.0]\nswings_per_timing = 10\n")
    assert load_pendulum(f).swings_per_timing == 10
    assert main(["--pendulum", str(f), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["J_kg_m2"] == pytest.approx(0.031439, abs=1e-6)
    assert main(["--pendulum", "bifilar", "--mass", "1.2", "--length", "1m", "--spacing", "0.4m",
                 "--periods", "2"]) == 2  # a mass without its unit
    assert "unit" in capsys.readouterr().err


def test_parse_quantity():
    assert parse_quantity("1.2kg", "mass") == pytest.approx(1.2)
    assert parse_quantity("850 g", "mass") == pytest.approx(0.85)
    assert parse_quantity("400mm", "length") == pytest.approx(0.4)
    with pytest.raises(ValueError):
        parse_quantity("1.2", "mass")
    with pytest.raises(ValueError):
        parse_quantity("1.2m", "mass")
