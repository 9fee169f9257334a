"""The plant's parts without processes: truth, physics, scheduler, faults, replay reader, onboard, docs."""

from __future__ import annotations

import json
import math
import struct
import tomllib
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from benchtool.cli.plant import main as plant_main
from benchtool.cli.plant import signing_key_bytes
from benchtool.plant.contract_doc import render_board_contract
from benchtool.plant.errors import PlantConfigError
from benchtool.plant.faults import parse_fault
from benchtool.plant.onboard import Onboard
from benchtool.plant.physics import Physics
from benchtool.plant.replay import read_tlog
from benchtool.plant.sched import Scheduler
from benchtool.plant.truth import DEFAULT_AIRFRAME, load_truth
from benchtool.protocols import board_contract as bc

REPO = Path(__file__).resolve().parents[2]


def test_board_contract_doc_is_up_to_date():
    committed = (REPO / "docs" / "board-contract.md").read_text(encoding="utf-8")
    assert committed == render_board_contract(), (
        "run: python -m benchtool.plant.contract_doc > docs/board-contract.md"
    )
    for p in bc.ALL_PARAMS:
        assert f"`{p.name}`" in committed
    for name, _ in bc.EVENT_FIELDS:
        assert f"`{name}`" in committed


def test_fault_specs_parse_and_bad_ones_name_the_problem():
    f = parse_fault("link-drop@3+2")
    assert (f.name, f.at_s, f.duration_s, f.arg) == ("link-drop", 3.0, 2.0, None)
    assert parse_fault("motor-fail@5:3").arg == 3
    assert parse_fault("heartbeat-stop@5").duration_s is None
    for bad, words in (
        ("nonsense@1", "unknown fault"),
        ("motor-fail@1", "motor number"),
        ("heartbeat-stop", "bad --fault"),
        ("battery-collapse@1+2", "permanent"),
    ):
        with pytest.raises(PlantConfigError, match=words):
            parse_fault(bad)


def test_scheduler_runs_in_time_order_without_drift_and_honours_cancel():
    s = Scheduler()
    seen = []
    s.every(0.1, lambda t: seen.append(("a", t)), "a", 0.0)
    s.at(0.25, lambda t: seen.append(("b", t)))
    s.at(0.35, lambda t: seen.append(("c", t)), "c")
    s.cancel("c")
    while (ev := s.pop_due(1000.05)) is not None:
        ev[1](ev[0])
        if len(seen) > 20000:
            break
    ticks = [t for k, t in seen if k == "a"]
    assert ticks[:3] == [0.0, 0.1, 0.2]
    assert ticks[-1] == pytest.approx(1000.0, abs=1e-9)  # start + k * period, not a running sum
    assert ("b", 0.25) in seen and not any(k == "c" for k, _ in seen)
    assert [t for _, t in seen] == sorted(t for _, t in seen)


def test_truth_follows_the_airframe_file_and_the_seed():
    air = tomllib.loads(DEFAULT_AIRFRAME.read_text())
    t0, t0b, t1 = load_truth(seed=0), load_truth(seed=0), load_truth(seed=1)
    assert t0.describe()["J_roll_kgm2"] == air["stand"]["J_roll_kgm2"]
    assert t0.motor_gain == t0b.motor_gain and t0.motor_gain != t1.motor_gain
    a = air["motors"]["asymmetry_pct"] / 100
    assert all(abs(g - 1) <= a for g in t0.motor_gain) and max(t0.motor_gain) - min(t0.motor_gain) > 0.005


def test_thrust_curve_is_linear_in_the_window_continuous_at_its_edges_and_falls_with_voltage():
    t = load_truth()
    m = t.airframe["motors"]
    lo, hi = m["u_lin_lo_us"], m["u_lin_hi_us"]
    for v in (12.6, 11.4, 10.8):
        c = t.c_T(v)
        for u in (lo, 250.0, 350.0, hi):
            assert t.thrust_N(u, v) == pytest.approx(c * u, rel=1e-12)
        for edge in (lo, hi):
            assert t.thrust_N(edge - 1e-6, v) == pytest.approx(t.thrust_N(edge + 1e-6, v), rel=1e-6)
        assert t.thrust_N(900.0, v) < c * 900.0  # saturates above the window
        assert t.thrust_N(60.0, v) < c * 60.0  # and is weaker below it
        assert t.thrust_N(m["u_dead_us"], v) == 0.0
    assert t.c_T(12.4) / t.c_T(11.4) == pytest.approx(1 + m["cT_per_volt"])
    assert t.c_T(m["cT_ref_voltage_V"]) == m["cT_ref_N_per_us"]


def test_motor_lag_is_first_order_with_the_declared_time_constant():
    t = load_truth()
    ph = Physics(t)
    ph.set_pwm(0, 1400.0)
    lag = t.airframe["motors"]["lag_s"]
    ph.advance_to(lag)
    assert ph.u_eff[0] == pytest.approx(400.0 * (1 - math.exp(-1)), rel=0.01)


def test_the_stand_accelerates_as_torque_over_inertia_against_dry_friction():
    t = load_truth()
    ph = Physics(t)
    st = t.airframe["stand"]
    ph.set_pwm(2, 1400.0)
    ph.set_pwm(3, 1300.0)
    ph.advance_to(0.5)  # motors settle (0.5 s = 16 lag constants)
    ph.roll, ph.rate = 0.0, 0.0
    tau = st["arm_d_m"] * (ph.thrust[2] - ph.thrust[3])
    assert tau > st["friction_coulomb_Nm"]
    ph.advance_to(0.6)
    expected = (tau - st["friction_coulomb_Nm"]) / st["J_roll_kgm2"]
    assert ph.rate / 0.1 == pytest.approx(expected, rel=0.03)  # viscous loss is small over 0.1 s


def test_battery_discharges_as_current_over_capacity_and_sags_under_load():
    t = load_truth()
    ph = Physics(t)
    rest_v = ph.voltage_V
    for i in range(4):
        ph.set_pwm(i, 1500.0)
    ph.advance_to(10.0)
    assert ph.voltage_V < rest_v - ph.current_A * t.airframe["battery"]["internal_resistance_ohm"] * 0.9
    cap_As = t.airframe["battery"]["capacity_mAh"] * 3.6
    assert 1.0 - ph.soc == pytest.approx(ph.consumed_As / cap_As, rel=1e-6)
    assert ph.consumed_As > 10.0  # several amps for 10 s


def test_stand_load_is_the_rig_plus_the_stand_motors_thrust_in_grams():
    t = load_truth(overrides={("thrust_stand", "motor"): 2})
    ph = Physics(t)
    ph.set_pwm(1, 1300.0)
    ph.advance_to(0.5)
    assert ph.stand_load_g() == pytest.approx(250.0 + ph.thrust[1] / 9.80665 * 1000.0)
    assert ph.thrust[1] > 1.0


def _tlog_bytes(n: int) -> tuple[bytes, list[bytes]]:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out, frames = b"", []
    for i in range(n):
        msg = mav.attitude_encode(i * 20, 0.01 * i, 0.0, 0.0, 0.0, 0.0, 0.0)
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        frames.append(bytes(buf))
        out += struct.pack(">Q", 1_700_000_000_000_000 + i * 20_000) + buf
    return out, frames


def test_tlog_reader_returns_every_frame_with_its_time(tmp_path):
    data, frames = _tlog_bytes(25)
    path = tmp_path / "x.tlog"
    path.write_bytes(data)
    got = read_tlog(path)
    assert [f for _, f in got] == frames
    assert [t for t, _ in got] == pytest.approx([0.02 * i for i in range(25)])
    (tmp_path / "bad.tlog").write_bytes(b"this is not a tlog at all\n" * 10)
    with pytest.raises(PlantConfigError, match="tlog"):
        read_tlog(tmp_path / "bad.tlog")
    with pytest.raises(PlantConfigError, match="not found"):
        read_tlog(tmp_path / "missing.tlog")


def test_signing_key_is_hex_or_a_hashed_passphrase():
    assert signing_key_bytes("00" * 31 + "ff") == bytes(31) + b"\xff"
    import hashlib

    assert signing_key_bytes("bench") == hashlib.sha256(b"bench").digest()


def _params():
    return {p.name: float(p.default) for p in bc.ALL_PARAMS}


def test_onboard_holds_zero_torque_at_the_reference_and_rolls_toward_a_positive_step():
    params = _params()
    ob = Onboard(params)
    s = ob.sample((0.0, 0.0, 0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), params)
    assert s.updated and s.pwm_us == [1000.0 + params["ETC_U_HOVER"]] * 4
    assert len(s.event_fields) == 58 and s.event_fields[bc.EVENT_INDEX["updated"]] == 1.0
    s = ob.sample((0.0, 0.0, 0.0, 0.0, 0.0, 0.0), (math.radians(45), 0.0, 0.0), params)
    u1, u2, u3, u4 = s.pwm_us
    tau_x = s.event_fields[bc.EVENT_INDEX["tau_x"]]
    # at rest beyond phi_l the torque is T_pp = c_phi Lambda(phi) = c_phi phi_l about +x
    assert tau_x == pytest.approx(params["ETC_C_PHI"] * params["ETC_PHI_L"], rel=1e-6)
    assert u3 - u4 == pytest.approx(tau_x / (params["ETC_ARM_D"] * params["ETC_CT"]), rel=1e-9)
    assert s.event_fields[bc.EVENT_INDEX["err_roll"]] == pytest.approx(math.radians(45))


def test_onboard_refuses_an_invalid_rule_parameter_and_keeps_the_old_rule():
    params = _params()
    ob = Onboard(params)
    rule = ob.rule
    params["ETC_ALPHA"] = 1.0  # the model requires alpha < 1
    assert ob.set_params(params) is not None
    assert ob.rule is rule


def test_describe_json_prints_the_truth(capsys):
    assert plant_main(["--describe", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["truth"]["J_roll_kgm2"] == load_truth().describe()["J_roll_kgm2"]
    assert out["schema"] == "benchtool/plant-truth"


def test_bad_options_exit_2_with_one_line(capsys):
    assert plant_main(["--describe", "--scale-protocol", "bogus"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bogus" in err[0]
    assert plant_main(["--describe", "--fault", "melt@3"]) == 2
    assert "unknown fault" in capsys.readouterr().err


def test_stand_load_history_answers_for_past_board_times():
    ph = Physics(load_truth())
    ph.keep_load_history = True
    ph.advance_to(1.0)
    before = ph.stand_load_g(0.5)
    ph.set_pwm(0, 1400.0)
    ph.advance_to(2.0)
    assert ph.stand_load_g(0.5) == before == pytest.approx(250.0)
    assert ph.stand_load_g(1.9) > 400.0
    assert ph.stand_load_g(5.0) == ph.stand_load_g()


def test_onboard_event_values_equal_the_models_lyapunov_functions():
    from benchtool.model import controller as ctl
    from benchtool.model import quaternion

    params = _params()
    params["ETC_RULE"] = float(bc.RuleCode.HEURISTIC)
    for variant in (0.0, 1.0):
        params["ETC_VARIANT"] = variant
        ob = Onboard(params)
        ref = (math.radians(40), 0.0, 0.0)
        for est in ((0.1, 0.01, -0.02, 0.3, 0.05, 0.01), (0.1005, 0.01, -0.02, 0.3, 0.05, 0.01)):
            s = ob.sample(est, ref, params)
            q = quaternion.error_quaternion(quaternion.from_euler(*est[:3]), quaternion.from_euler(*ref))
            w = list(est[3:])
            i = bc.EVENT_INDEX
            assert s.event_fields[i["V"]] == pytest.approx(
                float(ctl.lyapunov(q, w, ob.cp.J_hat, ob.cp)), rel=1e-12
            )
            vdot = float(ctl.lyapunov_rate(q, w, ob.tau, None, ob.cp))
            assert s.event_fields[i["Vdot"]] == pytest.approx(vdot, rel=1e-9, abs=1e-15)
            assert s.event_fields[i["phi"]] == pytest.approx(float(ctl.decompose(q).phi), rel=1e-12)
        assert s.event_fields[i["updated"]] == 0.0  # the second state is within delta_e: held


def test_idle_fast_path_equals_stepping():
    a, b = Physics(load_truth()), Physics(load_truth())
    for ph in (a, b):
        ph.set_pwm(0, 1300.0)
        ph.advance_to(0.2)
        ph.set_pwm(0, 1000.0)
    a.advance_to(0.5)  # still spinning down: stepped
    b.advance_to(0.5)
    a.advance_to(3.0)  # quiescent: closed form
    for _ in range(round((3.0 - b.t_s) / b.dt_s)):
        b.step()
    assert a.t_s == pytest.approx(b.t_s) and a.steps == b.steps
    assert a.soc == pytest.approx(b.soc, rel=1e-12)
    assert a.voltage_V == pytest.approx(b.voltage_V, rel=1e-9)
    assert a.u_eff == pytest.approx(b.u_eff, rel=1e-6, abs=1e-12)
    assert (a.roll, a.rate) == (b.roll, b.rate)
