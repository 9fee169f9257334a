"""The CLI as a demanding user meets it: bad input gets ONE line naming the problem and the right exit code
(2 usage/config, 1 a failed run), never a traceback, never a silently wrong number.

Each case here was a defect (a traceback, a hang, or a wrong number accepted) found by exercising the verbs.
Most run in-process through `benchtool.cli.main` (equivalent: every verb's body is wrapped by run_verb); a few
run as subprocesses where the process boundary is the point (tracebacks, a board nobody listens on).
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchtool.cli import main

REPO = Path(__file__).resolve().parents[1]
QUAD = str(REPO / "calibrations" / "thesis-quad.toml")
PENDULUM = ["--pendulum", "bifilar", "--mass", "1kg", "--length", "1m", "--spacing", "0.4m", "--periods", "2"]


@pytest.fixture(scope="module")
def junk(tmp_path_factory) -> dict[str, str]:
    """Files a user points at by mistake: binary garbage, an empty file, a folder, a truncated TOML."""
    d = tmp_path_factory.mktemp("junk")
    (d / "binary.bin").write_bytes(b"\x00\xff\x13garbage\r\x89PNG\r\n\x1a\n\xfa\xfb" * 40)
    (d / "binary.toml").write_bytes(b'kind = "bifilar"\n\xff\xfe\x00')
    (d / "empty").write_bytes(b"")
    (d / "folder").mkdir()
    (d / "trunc.toml").write_text('[[part]]\nname = "a"\nmass_g = [')
    (d / "pendulum.toml").write_text('kind = "bifilar"\nmass_kg = 1.0\nlength_m = 1.0\nspacing_m = 0.4\n'
                                     'timings_s = [2.0, 2.1]\ng_m_s2 = 98.1\n')
    (d / "list.json").write_text("[1, 2]")
    return {p.name: str(p) for p in d.iterdir()}


def one_line_error(capsys, argv: list[str], code: int, *needles: str) -> str:
    rc = main(argv)
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert rc == code, (argv, rc, cap.err)
    assert len(lines) == 1, (argv, cap.err)
    assert "Traceback" not in cap.err and "internal error" not in cap.err, cap.err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    if "--json" in argv:
        assert cap.out == "", cap.out  # no half a JSON object on stdout
    return lines[0]


# (argv, exit code, text the one line must contain); "{name}" is replaced by the junk file of that name
USAGE_CASES = [
    # fit: binary input was a csv.Error traceback; NaN offset a LinAlgError; the rest wrong numbers
    (["fit", "{binary.bin}"], 2, "not a CSV"),
    (["fit", "{binary.bin}", "--json"], 2, "not a CSV"),
    (["fit", "{folder}"], 2, "no CSV"),
    (["fit", "{empty}"], 2, "empty"),
    (["fit", "x.csv", "--window", "600:100"], 2, "--window"),
    (["fit", "x.csv", "--window", "100:inf"], 2, "--window"),
    (["fit", "x.csv", "--window=-100:600"], 2, "--window"),
    (["fit", "x.csv", "--offset", "nan"], 2, "--offset"),
    (["fit", "x.csv", "--arm-d", "0"], 2, "--arm-d"),
    (["fit", "x.csv", "--arm-d", "-0.3"], 2, "--arm-d"),
    (["fit", "x.csv", "--cells", "-3"], 2, "--cells"),
    (["fit", "x.csv", "--tolerance", "nan"], 2, "--tolerance"),
    (["fit", "x.csv", "--slope-tolerance", "-1"], 2, "--slope-tolerance"),
    (["fit", "x.csv", "--voltage-range", "0:1"], 2, "--voltage-range"),
    (["fit", "x.csv", "--tare", "some"], 2, "--tare"),
    (["fit", "x.csv", "--tare", "nan"], 2, "--tare"),
    (["fit", "x.csv", "--ramp-bin", "0"], 2, "--ramp-bin"),
    (["fit", "x.csv", "--motor-tau", "-0.1"], 2, "--motor-tau"),
    (["fit", "x.csv", "--min-window", "-5"], 2, "--min-window"),
    (["fit", "x.csv", "--format", "csv"], 2, "--pwm-column"),
    (["fit", "x.csv", "--thrust-column", "F"], 2, "only with --format csv"),
    # simulate: tracebacks (duration < 1 sample at the default rate, negative seed, overflow) and a hang
    (["simulate", "--duration", "1e-9"], 2, "shorter than one sample"),
    (["simulate", "--seed", "-1", "--runs", "3"], 2, "--seed"),
    (["simulate", "--rule", "3.18", "--delta-e", "1e308", "--json"], 2, "--delta-e"),
    (["simulate", "--rate", "1e9", "--duration", "1"], 2, "--rate"),
    (["simulate", "--rate", "1000", "--duration", "3000"], 2, "samples"),
    (["simulate", "--substeps", "100000"], 2, "--substeps"),
    (["simulate", "--rate", "1e-3", "--duration", "2000"], 2, "--rate"),  # 1e6 RK4 steps a sample: a hang
    (["simulate", "--rate", "1000", "--duration", "1000", "--substeps", "1000"], 2, "RK4 steps"),
    (["simulate", "--scenario", "stand-step", "--initial-state", "angles"], 2, "--initial-state"),
    (["simulate", "--runs", "10", "--memory", "1 potato"], 2, "--memory"),
    (["sweep", "--rule", "3.17", "--alpha", "0.1", "--runs", "2", "--scheduler", "none",
      "--out", "/proc/x/y"], 2, "--out"),
    (["sweep", "--rule", "3.18", "--delta-e", "log:0:1:3", "--out", "x"], 2, "--delta-e"),
    (["simulate", "--rule", "bogus"], 2, "unknown rule"),
    (["simulate", "--variant", "bogus"], 2, "unknown variant"),
    # plant: a binary airframe was a UnicodeDecodeError traceback; NaN CoM offset accepted
    (["plant", "--airframe", "{binary.bin}", "--describe"], 2, "airframe"),
    (["plant", "--airframe", "{trunc.toml}", "--describe"], 2, "airframe"),
    (["plant", "--com-offset", "nan", "--describe", "--json"], 2, "--com-offset"),
    (["plant", "--scale-rate", "0", "--describe"], 2, "--scale-rate"),
    # calibrate: NaN PWM step ("cannot convert float NaN"), a hang on a 0.0001 us step, typo'd limits never
    # checked, --motor 0 "completing" a sweep with no thrust, zero dwell/settle, NaN timeouts
    (["calibrate", "--dry-run", "--pwm", "1900:1100:25"], 2, "--pwm"),
    (["calibrate", "--dry-run", "--sweep", "ramp", "--ramp-rate", "0"], 2, "--ramp-rate"),
    (["calibrate", "--dry-run", "--sweep", "ramp", "--ramp-rate", "fast"], 2, "--ramp-rate"),
    (["calibrate", "--dry-run", "--sweep", "ramp", "--pwm", "1100:1100:25"], 2, "LO < HI"),
    (["calibrate", "--dry-run", "--pwm", "1100:1900:0"], 2, "--pwm"),
    (["calibrate", "--dry-run", "--pwm", "1100:1900:nan"], 2, "--pwm"),
    (["calibrate", "--dry-run", "--pwm", "1100:1900:inf"], 2, "--pwm"),
    (["calibrate", "--dry-run", "--pwm", "1100:1900:0.0001"], 2, "--pwm"),
    (["calibrate", "--dry-run", "--repeat", "100000", "--json"], 2, "steps"),
    (["calibrate", "--dry-run", "--dwell", "1.2.3"], 2, "--dwell"),
    (["calibrate", "--dry-run", "--dwell", "0"], 2, "--dwell"),
    (["calibrate", "--dry-run", "--dwell", "1e-9s"], 2, "shorter than"),  # no reading to average
    (["calibrate", "--dry-run", "--dwell", "2parsecs"], 2, "--dwell"),
    (["calibrate", "--dry-run", "--settle", "0N"], 2, "--settle"),
    (["calibrate", "--dry-run", "--settle", "1e999N"], 2, "--settle"),
    (["calibrate", "--dry-run", "--settle", "500lb"], 2, "--settle"),
    (["calibrate", "--dry-run", "--settle-timeout", "0"], 2, "--settle-timeout"),
    (["calibrate", "--dry-run", "--limit", "trust_N<=8"], 2, "trust_N"),
    (["calibrate", "--dry-run", "--limit", "flux<=3"], 2, "flux"),
    (["calibrate", "--dry-run", "--motor", "0"], 2, "--motor"),
    (["calibrate", "--dry-run", "--lever-ratio", "nan"], 2, "--lever-ratio"),
    (["calibrate", "--dry-run", "--heartbeat-timeout", "nan"], 2, "--heartbeat-timeout"),
    (["calibrate", "--dry-run", "--baud", "0"], 2, "--baud"),
    (["calibrate", "--board", "tcp:127.0.0.1:1", "--scale", "/dev/null", "--scale-protocol", "mt-sics",
      "--out", "{empty}", "--yes"], 2, "not a folder"),
    # scale-cal: '1.2.3g' was a traceback; inf mass, NaN wait accepted; the store was found bad only after the
    # mass had been put on
    (["scale-cal", "--scale", "/dev/null", "--scale-protocol", "mt-sics", "--mass", "1.2.3g"], 2, "--mass"),
    (["scale-cal", "--scale", "/dev/null", "--scale-protocol", "mt-sics", "--mass", "1e999kg"], 2, "--mass"),
    (["scale-cal", "--scale", "/dev/null", "--scale-protocol", "mt-sics", "--mass", "2 parsecs"], 2,
     "--mass"),
    (["scale-cal", "--scale", "/dev/null", "--scale-protocol", "mt-sics", "--mass", "500g", "--wait", "nan"],
     2, "--wait"),
    (["scale-cal", "--scale", "/dev/null", "--scale-protocol", "mt-sics", "--mass", "500g", "--store",
      "{binary.bin}"], 2, "unreadable calibration store"),
    (["scale-cal", "--scale", "/dev/null", "--scale-protocol", "mt-sics", "--mass", "500g", "--store",
      "{list.json}", "--json"], 2, "unreadable calibration store"),
    (["scale-cal", "--scale", "/dev/null", "--scale-protocol", "mt-sics", "--mass", "500g", "--store",
      "{folder}"], 2, "folder"),
    (["scale-cal", "--scale", "/dev/null", "--scale-protocol", "mt-sics", "--mass", "500g", "--store",
      "/proc/benchtool-x/store.json"], 2, "cannot write"),
    # inertia: binary parts/pendulum files were tracebacks; the rest gave J <= 0, NaN, or a silent default
    (["inertia", "{binary.bin}"], 2, "not a text"),
    (["inertia", "--pendulum", "{binary.bin}"], 2, "give bifilar"),
    (["inertia", "--pendulum", "{binary.toml}"], 2, "not a text"),
    (["inertia", "{trunc.toml}"], 2, "TOML"),
    (["inertia", QUAD, "--uncertainty", "montecarlo", "--seed", "-1"], 2, "--seed"),
    (["inertia", QUAD, "--uncertainty", "montecarlo", "--samples", "1000000000"], 2, "--samples"),
    (["inertia", QUAD, "--about", "0,0,nanm"], 2, "--about"),
    (["inertia", QUAD, "--out", "{folder}"], 2, "--out"),
    (["inertia", QUAD, "--out", "/proc/benchtool-x/j.json", "--json"], 2, "--out"),
    (["inertia", *PENDULUM, "--tare-kg-m2", "nan"], 2, "--tare-kg-m2"),
    (["inertia", *PENDULUM, "--tare-kg-m2", "100"], 2, "tare"),
    (["inertia", *PENDULUM, "--g-m-s2", "0"], 2, "--g-m-s2"),
    (["inertia", *PENDULUM, "--g-m-s2", "98.1"], 2, "--g-m-s2"),
    (["inertia", "--pendulum", "{pendulum.toml}"], 2, "g_m_s2"),
    (["inertia", "--identify", "x.tlog", "--ct-N-per-us", "0"], 2, "--ct-N-per-us"),
    (["inertia", "--identify", "x.tlog", "--ct-N-per-us", "-1"], 2, "--ct-N-per-us"),
    (["inertia", "--identify", "x.tlog", "--arm", "0m"], 2, "--arm"),
    (["inertia", "--identify", "x.tlog", "--lag=-1s"], 2, "--lag"),
    (["inertia", "--identify", "x.tlog", "--window", "0s"], 2, "--window"),
    (["inertia", "--identify", "x.tlog", "--motors", "3,3"], 2, "--motors"),
    (["inertia", "--identify", "x.tlog", "--from-s", "nan"], 2, "--from-s"),
    (["inertia", "--identify", "x.tlog", "--from-s", "100", "--to-s", "10"], 2, "--from-s"),
    # step: a folder as campaign/calibration/inertia was an IsADirectoryError traceback
    (["step", "--dry-run", "--campaign", "{folder}"], 2, "Is a directory"),
    (["step", "--dry-run", "--campaign", "table5_2", "--calibration", "{folder}"], 2, "Is a directory"),
    (["step", "--dry-run", "--campaign", "table5_2", "--inertia", "{folder}", "--json"], 2, "Is a directory"),
    (["step", "--campaign", "table5_2", "--board", "tcp:127.0.0.1:1", "--heartbeat-timeout", "nan"], 2,
     "--heartbeat-timeout"),
    (["step", "--campaign", "table5_2", "--board", "tcp:127.0.0.1:1", "--out", "{empty}"], 2, "not a folder"),
    (["step", "--dry-run", "--campaign", "table5_2", "--gcs-failsafe-timeout", "0.5"], 2,
     "--gcs-failsafe-timeout"),
    (["step", "--dry-run", "--campaign", "table5_2", "--runs", ",,"], 2, "--runs"),
    (["step", "--campaign", "table5_2", "--board", "tcp:127.0.0.1:1", "--out", "/proc/benchtool-x"], 2,
     "cannot create --out"),
    (["fit", "x.csv", "--out", "/proc/benchtool-x"], 2, "no such file or folder"),
    # report / export
    (["report", "{binary.bin}", "--out", "/proc/benchtool-x"], 2, "--out"),
    (["report", "{binary.bin}", "--out", "{empty}", "--json"], 2, "--out"),
    (["report", "{binary.bin}", "--out", "{folder}/r", "--window", "600:100"], 2, "--window"),
    (["export", "{binary.bin}", "--out", "{folder}/e", "--json"], 2, "no MAVLink or DataFlash"),
    # demo: --speed 0 silently became 20; NaN and negative speeds were tracebacks
    (["demo", "--speed", "0", "--out", "{folder}/d"], 2, "--speed"),
    (["demo", "--speed", "nan", "--out", "{folder}/d"], 2, "--speed"),
    (["demo", "--speed", "-3", "--out", "{folder}/d", "--json"], 2, "--speed"),
    (["demo", "--out", "{empty}"], 2, "not a folder"),
    (["demo", "--out", "/proc/benchtool-x"], 2, "cannot create --out"),
    # firmware
    (["firmware", "install", "--board", "tcp:127.0.0.1:1", "--heartbeat-timeout", "nan"], 2,
     "--heartbeat-timeout"),
    (["firmware", "script", "--out", "/proc/benchtool-x"], 2, "cannot create --out"),
    (["firmware", "script", "--out", "{empty}", "--json"], 2, "not a folder"),
]


@pytest.mark.parametrize("argv,code,needle", USAGE_CASES, ids=[" ".join(c[0])[:70] for c in USAGE_CASES])
def test_bad_input_is_one_line(capsys, junk, argv, code, needle):
    one_line_error(capsys, [_expand(a, junk) for a in argv], code, needle)


def _expand(arg: str, junk: dict[str, str]) -> str:
    for name, path in junk.items():
        arg = arg.replace("{" + name + "}", path)
    assert "{" not in arg, arg
    return arg


@pytest.mark.parametrize("setting,value,needle", [
    ("J_roll_kgm2", '"heavy"', "must be a finite number"),   # was accepted; the plant then made up physics
    ("J_roll_kgm2", "nan", "must be a finite number"),
    ("J_roll_kgm2", "-1", "must not be negative"),
    ("cells", "0", "must be > 0"),
    ("lag_s", None, "motors.lag_s: missing"),                 # was a KeyError traceback
])
def test_plant_airframe_values_are_checked(capsys, tmp_path, setting, value, needle):
    text = (REPO / "calibrations" / "thesis-stand.toml").read_text().splitlines()
    lines = [ln for ln in text if not ln.startswith(f"{setting} =")]
    if value is not None:
        lines = [f"{setting} = {value}" if ln.startswith(f"{setting} =") else ln for ln in text]
    af = tmp_path / "airframe.toml"
    af.write_text("\n".join(lines) + "\n")
    one_line_error(capsys, ["plant", "--airframe", str(af), "--describe", "--json"], 2, needle)


# --- the real data ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,code,needle", [
    ("xNova-SR-steps.csv", 2, "no interval"),      # through the origin no auto window passes (docs/fit.md)
    ("xNova-SR-steps-up.csv", 2, "no interval"),
    ("xNova-SR-ramp.csv", 2, "closest: ["),  # a ramp is read now; through the origin no window passes either
])
def test_fit_tyto_real_files_refuse_auto_window_in_one_line(capsys, realdata, name, code, needle):
    one_line_error(capsys, ["fit", str(realdata / name), "--format", "tyto", "--json"], code, needle)


def test_fit_real_tyto_file_as_benchtool_and_log_as_csv(capsys, realdata):
    one_line_error(capsys, ["fit", str(realdata / "xNova-SR-steps.csv"), "--format", "benchtool"], 2,
                   "not a benchtool raw.csv")
    one_line_error(capsys, ["fit", str(realdata / "ardupilot-test.BIN")], 2, "not a CSV")


def test_fit_unwritable_out_is_named(capsys, realdata, junk):
    tyto = str(realdata / "xNova-SR-steps.csv")
    one_line_error(capsys, ["fit", tyto, "--window", "100:600", "--out", "/proc/benchtool-x"], 2,
                   "cannot create --out")
    one_line_error(capsys, ["fit", tyto, "--window", "100:600", "--out", junk["empty"], "--json"], 2,
                   "not a folder")


def test_fit_real_tyto_given_window_is_a_number(capsys, realdata):
    assert main(["fit", str(realdata / "xNova-SR-steps.csv"), "--format", "tyto", "--window", "100:600",
                 "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert 5e-3 < s["c_T_N_per_us"] < 9e-3 and s["window_us"] == [100.0, 600.0]


def test_report_and_export_real_dataflash(capsys, realdata, tmp_path):
    log = str(realdata / "ardupilot-test.BIN")
    assert main(["report", log, "--out", str(tmp_path / "r"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["runs"][0]["name"] == "ardupilot-test"
    assert main(["export", log, "--types", "ATT", "--out", str(tmp_path / "e"), "--json"]) == 0
    ex = json.loads(capsys.readouterr().out)
    # pymavlink's own decoding is the reference: 24 ATT messages in this cut-short log
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(log)
    n = 0
    while m.recv_match(type="ATT") is not None:
        n += 1
    assert ex["counts"]["ATT"] == n
    one_line_error(capsys, ["export", log, "--types", "NOPE", "--out", str(tmp_path / "e2")], 2, "NOPE")


# --- subprocesses: no traceback crosses the process boundary, a board nobody listens on ------------------
def _run(*argv: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "benchtool", *argv], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


def _assert_one_line(proc: subprocess.CompletedProcess, code: int, needle: str) -> None:
    assert proc.returncode == code, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_subprocess_binary_inputs_never_a_traceback(junk):
    _assert_one_line(_run("fit", junk["binary.bin"], "--json"), 2, "not a CSV")
    _assert_one_line(_run("inertia", junk["binary.bin"]), 2, "not a text")


@pytest.mark.parametrize("scheme,verb", [("udpin", "calibrate"), ("udpin", "step"), ("tcp", "calibrate"),
                                         ("udpin", "firmware"), ("tcp", "firmware")])
def test_board_nobody_listens_on_fails_within_heartbeat_timeout(tmp_path, scheme, verb):
    url = f"{scheme}:127.0.0.1:{_free_port()}"
    if verb == "calibrate":
        argv = ["calibrate", "--board", url, "--scale", "/dev/null", "--scale-protocol", "mt-sics", "--yes",
                "--out", str(tmp_path / "c"), "--heartbeat-timeout", "1", "--json"]
    elif verb == "firmware":
        argv = ["firmware", "install", "--board", url, "--heartbeat-timeout", "1", "--json"]
    else:
        argv = ["step", "--campaign", "table5_2", "--board", url, "--out", str(tmp_path / "s"),
                "--heartbeat-timeout", "1", "--json"]
    t0 = time.monotonic()
    proc = _run(*argv, timeout=30)
    elapsed = time.monotonic() - t0
    _assert_one_line(proc, 1, "heartbeat" if scheme == "udpin" else "Connection refused")
    assert proc.stdout == ""  # --json: no object for a run that never started
    assert elapsed < 15  # the 1 s heartbeat timeout plus start-up, not a hang


def test_scale_that_does_not_exist_is_one_line(tmp_path):
    store = tmp_path / "store.json"
    proc = _run("scale-cal", "--scale", str(tmp_path / "no-such-tty"), "--scale-protocol", "mt-sics",
                "--mass", "500 lb", "--yes", "--store", str(store))
    _assert_one_line(proc, 1, "cannot open")


def test_calibrate_binary_scale_store_on_a_live_plant(tmp_path, junk):
    """The store is read once the scale answers: a binary store was a UnicodeDecodeError traceback."""
    from benchtool.plant.launcher import start_plant

    with start_plant(speed=20, scale_protocol="mt-sics", record=False) as plant:
        proc = _run("calibrate", "--board", plant.mavlink_url, "--scale", plant.scale_port,
                    "--scale-protocol", "mt-sics", "--yes", "--out", str(tmp_path / "c"), "--pwm",
                    "1100:1200:100", "--dwell", "0.3s", "--scale-store", junk["binary.bin"], timeout=60)
    _assert_one_line(proc, 2, "unreadable calibration store")


def _strict_json(text: str):
    def refuse(name: str):
        raise AssertionError(f"{name} in --json output: not JSON (jq and other strict readers refuse it)")

    return json.loads(text, parse_constant=refuse)


def test_json_output_is_strict_json_with_null_for_nan(capsys, realdata):
    """Two plateaus in the window, two parameters: no confidence interval. It was printed as NaN."""
    assert main(["fit", str(realdata / "xNova-SR-steps.csv"), "--window", "140:200", "--affine",
                 "--json"]) == 0
    s = _strict_json(capsys.readouterr().out)
    assert s["levels"][0]["ci95_N_per_us"] is None
    assert s["levels"][0]["c_T_N_per_us"] > 0


@pytest.mark.parametrize("exc,code,needle", [
    (IsADirectoryError(21, "Is a directory", "some/folder"), 2, "cannot use some/folder: Is a directory"),
    (PermissionError(13, "Permission denied", "/root/x"), 2, "cannot use /root/x"),
    (OSError(28, "No space left on device"), 1, "failed: No space left on device"),
    (UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte"), 2,
     "not text"),
    (RuntimeError("two\nlines"), 1, "internal error: RuntimeError: two lines"),
])
def test_run_verb_last_resort_is_one_line(capsys, exc, code, needle):
    from benchtool.cli.common import run_verb

    def body():
        raise exc

    assert run_verb("demo", body) == code
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and needle in err and "Traceback" not in err, err
