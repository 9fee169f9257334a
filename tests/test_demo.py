"""CI's shortened demo: the whole bench on the replay plant, so the demo cannot rot.

Runs `benchtool demo --quick` once per session as a user would, then checks what it produced: every step
succeeded, the report has one campaign row per run with the plant's own update counts, nothing is left
running, and (where Chromium is installed) the HTML report shows every plot in a headless browser.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from benchtool.procedures.demo import demo_plan


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    proc = subprocess.run(
        [sys.executable, "-m", "benchtool", "demo", "--quick", "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, (proc.stdout[-3000:], proc.stderr[-3000:])
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    return out, summary


def test_dry_run_lists_the_commands_of_the_real_bench():
    proc = subprocess.run([sys.executable, "-m", "benchtool", "demo", "--dry-run", "--json"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    steps = json.loads(proc.stdout)["steps"]
    assert [s["name"] for s in steps] == [s.name for s in demo_plan()]
    verbs = [s["argv"][0] for s in steps]
    assert verbs == ["simulate", "calibrate", "fit", "inertia", "step", "report"]
    calibrate = steps[1]["argv"]
    assert calibrate[calibrate.index("--board") + 1] == "tcp:127.0.0.1:5760"


def test_every_step_succeeded_and_the_plant_is_gone(demo_run):
    out, summary = demo_run
    assert summary["ok"] is True
    assert [s["step"] for s in summary["steps"]] == [s.name for s in demo_plan(quick=True)]
    assert all(s["returncode"] == 0 for s in summary["steps"])
    pid = summary["plant_pid"]
    assert isinstance(pid, int)
    assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text().lower()
    for rel in ("simulation/table-3-2.md", "calibration/calibration.json", "calibration/raw.csv",
                "inertia.json", "report/report.html", "report/metrics.json", "report/metrics.csv"):
        assert (out / rel).is_file(), rel


def _board_log(tlog: Path) -> tuple[list[tuple[float, float]], float]:
    """Decoded by pymavlink itself: (board time s, updated flag) of every event message, and the board
    time of the largest step of the reference the board echoed (ATTITUDE_TARGET)."""
    from pymavlink import mavutil

    from benchtool.model.quaternion import from_mavlink, to_euler

    conn = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    events, targets = [], []
    while (msg := conn.recv_match(type=["DEBUG_FLOAT_ARRAY", "ATTITUDE_TARGET"])) is not None:
        if msg.get_type() == "ATTITUDE_TARGET":
            roll = float(to_euler(from_mavlink(list(msg.q)))[0])
            targets.append((msg.time_boot_ms / 1e3, roll))
        elif msg.name == "ETC":
            events.append((msg.time_usec / 1e6, msg.data[0]))
    jumps = [(abs(b[1] - a[1]), b[0]) for a, b in zip(targets, targets[1:])]
    return events, max(jumps)[1]


def test_report_counts_are_the_plants_own(demo_run):
    """Each run's update counts in the report equal the updates the plant's controller flagged."""
    out, summary = demo_run
    metrics = json.loads((out / "report" / "metrics.json").read_text())
    runs = {Path(r["path"]).name: r for r in metrics["runs"]}
    tlogs = sorted((out / "logs").rglob("*.tlog"))
    assert len(tlogs) == len(summary["steps"][4]["summary"]["runs"]) >= 2
    for tlog in tlogs:
        trig = runs[tlog.name]["triggers"]
        events, t_step = _board_log(tlog)
        flags = [f == 1.0 for _, f in events]
        assert trig["source"] == "event-messages"
        assert trig["total_updates"] == sum(flags)
        assert trig["baseline_samples"] == 250  # 5 s at the thesis's 50 Hz loop
        # the window: 250 loop samples from the step; the report places the step instant to within a
        # sample of the echo's board time, so one of the windows starting a sample either side must match
        k = min(range(len(events)), key=lambda i: abs(events[i][0] - t_step))
        candidates = {sum(flags[j:j + 250]) for j in (k - 1, k, k + 1)}
        assert trig["updates"] in candidates, (tlog.name, trig["updates"], candidates)


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


CHROME_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync"]

CHECK_IMAGES = """
<script>
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 100 && i.naturalHeight > 100; });
  var p = document.createElement('p'); p.id = 'bt-image-check';
  p.textContent = 'IMAGES ' + ok.length + '/' + imgs.length;
  document.body.appendChild(p);
});
</script>
"""


def test_html_report_shows_every_plot_in_a_headless_browser(demo_run, tmp_path):
    chromium = _chromium()
    if chromium is None:
        pytest.skip("no Chromium installed (.ci/run installs Debian's chromium where it can)")
    out, _ = demo_run
    html = (out / "report" / "report.html").read_text(encoding="utf-8")
    embedded = re.findall(r'<img[^>]+src="data:image/png;base64,([^"]+)"', html)
    assert len(embedded) >= 3  # the campaign chart and one figure per run
    for b64 in embedded:
        assert base64.b64decode(b64)[:8] == b"\x89PNG\r\n\x1a\n"
    probe = tmp_path / "report.html"
    probe.write_text(html.replace("</body>", CHECK_IMAGES + "</body>"), encoding="utf-8")
    profile = tmp_path / "profile"
    env = {**os.environ, "HOME": str(tmp_path)}
    dom = subprocess.run(
        [chromium, *CHROME_FLAGS, f"--user-data-dir={profile}", "--virtual-time-budget=10000",
         "--dump-dom", probe.as_uri()],
        capture_output=True, text=True, timeout=120, env=env,
    )
    m = re.search(r"IMAGES (\d+)/(\d+)", dom.stdout)
    assert m, dom.stderr[-1500:]
    assert int(m.group(1)) == int(m.group(2)) == len(embedded)
    shot = tmp_path / "report.png"
    subprocess.run(
        [chromium, *CHROME_FLAGS, f"--user-data-dir={profile}", "--window-size=1280,2400",
         f"--screenshot={shot}", probe.as_uri()],
        capture_output=True, text=True, timeout=120, env=env,
    )
    import matplotlib.image as mpimg

    pixels = mpimg.imread(shot)
    assert pixels.shape[0] >= 2000 and pixels.shape[1] >= 1200
    assert pixels[..., :3].std() > 0.05  # not a blank page: plots and tables drawn
