"""``magdrake run`` progress: the first line before Drake loads, build stages with times, the loop's
progress (a tqdm bar on a terminal, plain lines otherwise) and a summary with build and loop time
apart and RTF's definition, checked against metrics.json of the same run."""
from __future__ import annotations

import io
import json
import re
import subprocess
import sys
import textwrap
import time

import pytest

from magdrake import cli
from magdrake.builders.stages import mark_stage, reporting_build_stages

SCENARIO = textwrap.dedent("""
    name: progress_test
    description: a capsule near a fixed magnet
    simulation: {duration: 0.2, gravity: [0, 0, 0]}
    plant_config: {time_step: 0.001}
    robots:
    - !CapsuleRobot {name: cap, initial_pose: {rpy_deg: [0, 0, 20]}}
    actuators:
    - !FixedPermanentMagnet {name: pm, position: [0.2, 0, 0], moment: [5, 0, 0]}
    trajectories: [{kind: hold, headings: [[1, 0, 0]]}]
""")

# Runs the command line with ``print`` in magdrake.cli wrapped: each line says whether pydrake was
# imported when it was printed.
RUN = textwrap.dedent("""
    import builtins, sys
    from magdrake import cli
    def said(*a, **k):
        builtins.print(*a, **k)
        if a and str(a[0]).startswith("magdrake run"):
            builtins.print("[pydrake imported at the first line: %s]" % ("pydrake" in sys.modules), flush=True)
    cli.print = said
    sys.exit(cli.main(sys.argv[1:]))
""")


def test_first_line_at_once_then_stages_progress_and_summary(tmp_path):
    (tmp_path / "s.yaml").write_text(SCENARIO)
    out = tmp_path / "run"
    t0 = time.monotonic()
    p = subprocess.Popen([sys.executable, "-c", RUN, "run", str(tmp_path / "s.yaml"), "--out", str(out), "--no-report"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
    lines = [(time.monotonic() - t0, line.rstrip("\n")) for line in p.stdout]
    err = p.stderr.read()
    assert p.wait(timeout=600) == 0, err
    text = [t for _, t in lines]
    print(f"first line after {lines[0][0]:.2f} s, last after {lines[-1][0]:.2f} s")
    # The first line comes before Drake is imported (so within a second even on a loaded machine).
    assert text[0].startswith("magdrake run ") and "loading the scenario" in text[0]
    assert text[1] == "[pydrake imported at the first line: False]"
    # Build stages in order, each with its time, then the loop's progress lines (not a terminal).
    def index(pattern):
        return next(i for i, t in enumerate(text) if re.search(pattern, t))
    order = [index(p) for p in (r"building the diagram", r"^  plant \(.*\): \d+\.\d\d s$",
                                r"^  station \(.*\): \d+\.\d\d s$", r"^  control loop .*: \d+\.\d\d s$",
                                r"^  diagram \(.*\): \d+\.\d\d s$", r"^  initial state .*: \d+\.\d\d s$",
                                r"^  built in \d+\.\d\d s; simulating 0.2 s$", r"simulated 0.02 of 0.2 s \(10 %\)",
                                r"simulated 0.2 of 0.2 s \(100 %\)", r"^progress_test: status ok")]
    assert order == sorted(order), text
    progress = [t for t in text if re.match(r"  simulated [\d.]+ of 0.2 s", t)]
    assert len(progress) == 10 and all("RTF x" in t and "s left" in t for t in progress)
    assert not any("\r" in t for t in text)  # no carriage returns in a log
    # The summary states build and loop time apart and what RTF is, as metrics.json has them.
    m = json.loads((out / "metrics.json").read_text())
    summary = text[order[-1]]
    assert (f"build {m['build_time_s']:.2f} s + simulation loop {m['simulate_wall_time_s']:.2f} s = "
            f"{m['wall_time_s']:.2f} s wall clock" in summary)
    assert m["realtime_factor"] == pytest.approx(m["sim_time_s"] / m["simulate_wall_time_s"])
    assert f"RTF x{m['realtime_factor']:.2f} (simulated time / simulation-loop wall time, build excluded)" in summary


def test_quiet_prints_nothing(capsys):
    assert cli.main(["run", "--quiet", "no_such_scenario"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "unknown scenario" in captured.err
    assert cli.progress_reporter(True) == (None, None)


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_terminal_bar_shows_simulated_time_rtf_and_time_left():
    stream = _Terminal()
    show, close = cli.progress_reporter(False, stream)
    show(0.0, 2.0, 0.0)
    for k in range(1, 5):
        show(0.5 * k, 2.0, 0.25 * k)  # 2 simulated s per loop s
    close()
    frames = stream.getvalue().split("\r")
    assert frames[-1].strip().startswith("100%") and "2/2 s simulated" in frames[-1] and "RTF x2.00" in frames[-1]
    assert "left" in frames[-1]


def test_plain_progress_lines_every_tenth():
    buf = io.StringIO()
    show, close = cli.progress_lines()
    assert close is None
    sys_stdout, sys.stdout = sys.stdout, buf
    try:
        show(0.0, 1.0, 0.0)
        for k in range(1, 101):
            show(k / 100, 1.0, k / 50)  # half real time
    finally:
        sys.stdout = sys_stdout
    lines = buf.getvalue().splitlines()
    assert len(lines) == 10 and lines[0].startswith("  simulated 0.1 of 1 s (10 %), RTF x0.50")
    assert lines[4].endswith("about 1 s left") and lines[-1].endswith("about 0 s left")


def test_build_stages_report_the_time_since_the_previous_mark():
    got = []
    mark_stage("outside")  # no reporter: nothing happens
    with reporting_build_stages(lambda name, s: got.append((name, s))):
        time.sleep(0.05)
        mark_stage("a")
        mark_stage("b")
    mark_stage("after")
    assert [n for n, _ in got] == ["a", "b"] and got[0][1] >= 0.05 and 0 <= got[1][1] < got[0][1]
