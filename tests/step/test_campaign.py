"""Campaign files and plans, without hardware: validation names the field, the plan lists what will run."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import pytest

from benchtool.procedures.campaign import (
    CampaignError,
    build_plan,
    builtin_names,
    load_campaign,
    read_calibration_file,
    read_inertia_file,
)
from benchtool.procedures.campaign_inputs import InputFileError
from benchtool.procedures.campaign_steps import HoldReference
from benchtool.protocols.board_contract import ETC_PARAMS, RULE_NAMES

MINIMAL = """
[campaign]
name = "mini"
[controller]
c_T_N_per_us = 0.0065
J1_kg_m2 = 0.015
[[reference.step]]
roll_deg = -45
hold_s = 1.0
[[reference.step]]
roll_deg = 45
hold_s = 1.5
[[run]]
rule = "3.17"
alpha = 0.05
"""


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_builtin_table5_2_is_the_thesis_campaign():
    assert "table5_2" in builtin_names()
    c = load_campaign("table5_2")
    assert c.source == "builtin:table5_2"
    # Table 5.2: the periodic baseline, (3.12), (3.17) alpha 0.1 and 0.01, (3.18) delta_e 0.1 and 0.01.
    assert [(r.rule, r.alpha, r.delta_e) for r in c.runs] == [
        ("periodic", None, None), ("3.12", None, None), ("3.17", 0.1, None), ("3.17", 0.01, None),
        ("3.18", None, 0.1), ("3.18", None, 0.01)]
    # -45 deg then +45 deg, each held 5 s (Table 5.2 counts the first 5 s).
    rolls = [(s.roll_deg, s.hold_s) for s in c.reference.steps]
    assert (-45.0, 5.0) in rolls and (45.0, 5.0) in rolls
    assert rolls.index((45.0, 5.0)) == rolls.index((-45.0, 5.0)) + 1


def test_builtin_by_path_equals_by_name(tmp_path):
    import benchtool.procedures.campaign as mod

    path = Path(mod.__file__).parent / "campaigns" / "table5_2.toml"
    by_path, by_name = load_campaign(path), load_campaign("table5_2")
    assert by_path.runs == by_name.runs and by_path.sha256 == by_name.sha256


def test_plan_parameters_follow_the_runs_and_table_5_1():
    plan = build_plan(load_campaign("table5_2"), arm=True)
    assert len(plan.runs) == 6
    codes = [int(r.parameters["ETC_RULE"]) for r in plan.runs]
    assert codes == [RULE_NAMES[n] for n in ("periodic", "3.12", "3.17", "3.17", "3.18", "3.18")]
    assert [plan.runs[2].parameters["ETC_ALPHA"], plan.runs[3].parameters["ETC_ALPHA"]] == [0.1, 0.01]
    assert [plan.runs[4].parameters["ETC_DELTA_E"], plan.runs[5].parameters["ETC_DELTA_E"]] == [0.1, 0.01]
    for run in plan.runs:
        p = run.parameters
        assert set(p) == {q.name for q in ETC_PARAMS}  # every contract parameter is set
        assert p["ETC_R_PHI"] == 0.5  # Table 5.1 changed r_phi to 0.5
        assert math.isclose(p["ETC_PHI_L"], math.radians(10))
        assert math.isclose(p["ETC_PHI_U"], math.radians(175))
        assert p["ETC_C_PHI"] == 0.817 and p["ETC_VPHI_MAX"] == 1.425 and p["ETC_DELTA_PHI"] == 0.1999
        assert p["ETC_LOOP_HZ"] == 50 and p["ETC_CT"] == 6.536e-3 and p["ETC_J1"] == 0.0145
        actions = [s.action for s in run.steps]
        assert actions[0] == "set_params" and actions[1] == "arm" and actions[-2:] == ["level", "disarm"]
        holds = [s for s in run.steps if isinstance(s, HoldReference)]
        # the holds tile the run back to back
        assert [h.start_s for h in holds] == [0.0, 2.0, 7.0, 12.0]


def test_plan_without_arm_never_arms():
    plan = build_plan(load_campaign("table5_2"), arm=False)
    assert len(plan.runs) == 6 and all(r.steps for r in plan.runs)  # not vacuously true
    assert all(s.action not in ("arm", "disarm") for r in plan.runs for s in r.steps)
    assert all([s.action for s in r.steps][-1] == "level" for r in plan.runs)


def test_dry_run_json_shape():
    d = build_plan(load_campaign("table5_2")).to_json()
    json.dumps(d)  # serialisable
    assert len(d["runs"]) == 6
    r = d["runs"][4]
    assert r["rule"] == "3.18" and r["delta_e"] == 0.1 and r["parameters"]["ETC_DELTA_E"] == 0.1
    assert [s["roll_deg"] for s in r["reference"]] == [0.0, -45.0, 45.0, 0.0]
    assert r["duration_s"] == 15.0


def test_repeats_and_reference_repeat(tmp_path):
    text = MINIMAL.replace('name = "mini"', 'name = "mini"\nrepeats = 2').replace(
        "[[reference.step]]", "[reference]\nrepeat = 3\n[[reference.step]]", 1)
    plan = build_plan(load_campaign(write(tmp_path, text)))
    assert [r.id for r in plan.runs] == ["3.17-0.05-r1", "3.17-0.05-r2"]
    assert [s.roll_deg for s in plan.runs[0].reference] == [-45.0, 45.0] * 3
    assert sum(s.hold_s for s in plan.runs[0].reference) == pytest.approx(7.5)


def test_calibration_and_inertia_files_override_and_are_hashed(tmp_path):
    import hashlib

    cal = tmp_path / "calibration.json"
    cal.write_text(json.dumps({"recommended": {"c_T_N_per_us": 0.0071}, "fits": []}))
    inertia = tmp_path / "inertia.json"
    inertia.write_text(json.dumps({"inertia_kg_m2": [[0.016, 0, 0], [0, 0.017, 0], [0, 0, 0.029]]}))
    c = load_campaign(write(tmp_path, MINIMAL), calibration=cal, inertia=inertia)
    assert c.controller.c_T_N_per_us == 0.0071
    assert (c.controller.J1_kg_m2, c.controller.J2_kg_m2) == (0.016, 0.029)
    hashes = {f.role: f.sha256 for f in c.controller.files}
    assert hashes == {"calibration": hashlib.sha256(cal.read_bytes()).hexdigest(),
                      "inertia": hashlib.sha256(inertia.read_bytes()).hexdigest()}
    p = build_plan(c).runs[0].parameters
    assert (p["ETC_CT"], p["ETC_J1"], p["ETC_J2"]) == (0.0071, 0.016, 0.029)


def test_inertia_file_forms(tmp_path):
    a = tmp_path / "a.json"
    a.write_text(json.dumps({"J_roll_kg_m2": 0.0151}))
    assert read_inertia_file(a).values == {"J1_kg_m2": 0.0151}
    b = tmp_path / "b.json"
    b.write_text(json.dumps({"inertia_kg_m2": [0.01, 0.011, 0.02]}))
    assert read_inertia_file(b).values == {"J1_kg_m2": 0.01, "J2_kg_m2": 0.02}
    e = tmp_path / "e.json"
    e.write_text(json.dumps({"method": "identification", "axis": "roll", "J_kg_m2": 0.0152}))
    assert read_inertia_file(e).values == {"J1_kg_m2": 0.0152}
    e.write_text(json.dumps({"method": "identification", "axis": "yaw", "J_kg_m2": 0.03}))
    with pytest.raises(InputFileError, match="inertia"):
        read_inertia_file(e)
    c = tmp_path / "c.json"
    c.write_text(json.dumps({"J": 1}))
    with pytest.raises(InputFileError, match="inertia_kg_m2"):
        read_inertia_file(c)
    d = tmp_path / "d.json"
    d.write_text(json.dumps({"c_T_N_per_us": -1}))
    with pytest.raises(InputFileError, match="c_T_N_per_us"):
        read_calibration_file(d)


def test_inertia_from_a_parts_file(tmp_path):
    # one point mass of 0.5 kg at (0, 0.2, 0) and one at (0, -0.2, 0): Jx = Jz = 2 * 0.5 * 0.2^2, Jy = 0
    path = tmp_path / "parts.toml"
    path.write_text('[[part]]\nname = "a"\nshape = "point"\nmass_kg = 0.5\nposition_m = [0.0, 0.2, 0.0]\n'
                    '[[part]]\nname = "b"\nshape = "point"\nmass_kg = 0.5\nposition_m = [0.0, -0.2, 0.0]\n')
    ref = read_inertia_file(path)
    assert ref.values["J1_kg_m2"] == pytest.approx(0.04) and ref.values["J2_kg_m2"] == pytest.approx(0.04)


@pytest.mark.parametrize("edit,field", [
    (("rule = \"3.17\"", "rule = \"3.99\""), "run[0].rule"),
    (("alpha = 0.05", "alpha = 0.05\ndelta_e = 0.1"), "run[0].delta_e"),
    (("alpha = 0.05", "alpha = \"big\""), "run[0].alpha"),
    (("alpha = 0.05", "alpha = 1.5"), "run[0].alpha"),  # outside the contract's ETC_ALPHA [0, 1]
    (("alpha = 0.05", "alpah = 0.05"), "run[0].alpah"),  # a typo is an unknown field, not a silent default
    (("hold_s = 1.0", "hold_s = -1.0"), "reference.step[0].hold_s"),
    (("hold_s = 1.0", "hold_s = 1.0\npitch_deg = 95"), "reference.step[0].pitch_deg"),
    (("roll_deg = -45", "roll_deg = -95"), "reference.step[0].roll_deg"),
    (("J1_kg_m2 = 0.015", ""), "controller.J1_kg_m2"),
    (("c_T_N_per_us = 0.0065", "c_T_N_per_us = 0"), "controller.c_T_N_per_us"),
    (("[controller]", "[controller]\npreset = \"table9\""), "controller.preset"),
    (("[controller]", "[controller]\nloop_hz = 5000"), "controller.loop_hz"),
    (("[controller]", "[controller.params]\nETC_NOPE = 1\n[controller]"), "controller.params.ETC_NOPE"),
    (("[controller]", "[controller.params]\nETC_R_PHI = 1.0\n[controller]"), "controller.params.ETC_R_PHI"),
    (("[controller]", "[controller.params]\nETC_LOOP_HZ = 50.5\n[controller]"),
     "controller.params.ETC_LOOP_HZ"),
    (("name = \"mini\"", "name = \"mini\"\nrepeats = 0"), "campaign.repeats"),
    (("name = \"mini\"", "name = \"a b\""), "campaign.name"),
    (("name = \"mini\"", ""), "campaign.name"),
    (("[[reference.step]]", "[reference]\nrate_hz = 5\n[[reference.step]]"), "reference.rate_hz"),
    (("[[reference.step]]", "[reference]\nrate_hz = 1e9\n[[reference.step]]"), "reference.rate_hz"),
    (("[[reference.step]]", "[reference]\nrate_hz = nan\n[[reference.step]]"), "reference.rate_hz"),
    (("hold_s = 1.0", "hold_s = 1e12"), "reference.step[0].hold_s"),
    (("hold_s = 1.0", "hold_s = inf"), "reference.step[0].hold_s"),
    (("[[reference.step]]", "[reference]\nvia = \"smoke\"\n[[reference.step]]"), "reference.via"),
    (("[campaign]", "[safety]\nangle_limit_deg = -3\n[campaign]"), "safety.angle_limit_deg"),
    (("[campaign]", "[bogus]\n[campaign]"), "bogus"),
])
def test_bad_campaign_names_the_field(tmp_path, edit, field):
    text = MINIMAL.replace(*edit, 1)
    assert text != MINIMAL
    with pytest.raises(CampaignError) as info:
        load_campaign(write(tmp_path, text))
    assert info.value.field.startswith(field), str(info.value)
    assert str(tmp_path) in str(info.value)  # the file is named too


def test_duplicate_run_names_and_no_runs(tmp_path):
    two = MINIMAL + '[[run]]\nrule = "3.17"\nalpha = 0.05\n'
    with pytest.raises(CampaignError, match=r"run\[1\]\.name"):
        load_campaign(write(tmp_path, two))
    with pytest.raises(CampaignError, match=r"^.*: run: "):
        load_campaign(write(tmp_path, MINIMAL.split("[[run]]")[0]))


def test_not_toml_and_unknown_builtin(tmp_path):
    with pytest.raises(CampaignError, match="toml"):
        load_campaign(write(tmp_path, "[campaign\nname ="))
    with pytest.raises(CampaignError, match="table5_2"):  # the message lists the built-ins
        load_campaign("table9_9")


def test_range_check_can_be_waived_for_boards_with_wider_limits(tmp_path):
    text = MINIMAL.replace("alpha = 0.05", "alpha = 1.5")
    c = load_campaign(write(tmp_path, text), check_ranges=False)
    assert build_plan(c).runs[0].parameters["ETC_ALPHA"] == 1.5


def test_plan_values_survive_float32(tmp_path):
    # the board stores REAL32: the runner compares read-back values at float32 precision; make sure the plan's
    # values are representable to that precision (no value that float32 turns into something else entirely)
    for name, value in build_plan(load_campaign("table5_2")).runs[0].parameters.items():
        f32 = struct.unpack("<f", struct.pack("<f", value))[0]
        assert math.isclose(f32, value, rel_tol=1e-6, abs_tol=1e-12), name


def test_bad_calibration_file_in_a_campaign_names_the_field(tmp_path):
    cal = tmp_path / "cal.json"
    cal.write_text('{"c_T": 1}')
    with pytest.raises(CampaignError) as info:
        load_campaign(write(tmp_path, MINIMAL), calibration=cal)
    assert info.value.field == "controller.calibration" and "cal.json" in str(info.value)


def test_presets(tmp_path):
    text = MINIMAL.replace("[controller]", '[controller]\npreset = "table3_1"')
    t31 = build_plan(load_campaign(write(tmp_path, text))).runs[0]
    assert t31.parameters["ETC_R_PHI"] == 0.75 and t31.parameters["ETC_J1"] == 0.015  # J from the campaign
    explicit = MINIMAL.replace("[controller]", '[controller.params]\nETC_C_PHI = 0.5\n[controller]\n'
                               'preset = "explicit"')
    p = build_plan(load_campaign(write(tmp_path, explicit, "e.toml"))).runs[0].parameters
    assert p["ETC_C_PHI"] == 0.5
    assert p["ETC_R_PHI"] == 0.5  # the contract's default (Table 5.1) where nothing is given
