"""A run's reliability: signals, results folders, file-system errors, non-ok ends, loopback.

Each test drives the real command line in a subprocess and waits for a condition (rows in the
time series, a file on disk), never for a fixed time.
"""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import psutil
import pytest

from magdrake.analysis.run_data import load_run
from magdrake.results_folder import (MAX_NAME_LENGTH, ResultsFolderError, default_run_folder,
                                     prepare_results_folder, safe_folder_name)

# A capsule near a fixed magnet, long enough that a test can always interrupt it mid-run.
LONG = textwrap.dedent("""
    name: reliability_long
    description: a capsule near a fixed magnet, for 60 s
    simulation: {duration: 60.0, gravity: [0, 0, 0]}
    plant_config: {time_step: 0.001}
    robots:
    - !CapsuleRobot {name: cap, initial_pose: {rpy_deg: [0, 0, 20]}}
    actuators:
    - !FixedPermanentMagnet {name: pm, position: [0.2, 0, 0], moment: [5, 0, 0]}
    trajectories: [{kind: hold, headings: [[1, 0, 0]]}]
""")

# A capsule falls under gravity with nothing below it: it leaves a 2 cm workspace in ~64 ms.
FALLING = textwrap.dedent("""
    name: reliability_fall
    description: a capsule falls out of a small workspace
    simulation: {duration: 1.0, workspace_radius: 0.02}
    plant_config: {time_step: 0.001}
    robots:
    - !CapsuleRobot {name: cap}
""")

LIMIT = 300.0  # s: a load-tolerant bound for a condition to become true on a busy 2-core machine


def magdrake(*args, cwd=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "magdrake.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=timeout)


def start(*args, cwd=None):
    return subprocess.Popen([sys.executable, "-m", "magdrake.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=cwd)


def wait_for(condition, proc, what: str, limit: float = LIMIT):
    t0 = time.monotonic()
    while not condition():
        if proc.poll() is not None:
            raise AssertionError(f"the run ended (exit {proc.returncode}) before {what}: {proc.stderr.read()[-2000:]}")
        if time.monotonic() - t0 > limit:
            proc.kill()
            raise AssertionError(f"no {what} within {limit} s")
        time.sleep(0.05)


def logged_rows(path: Path) -> int:
    try:
        with open(path) as f:
            return sum(1 for _ in f) - 1
    except FileNotFoundError:
        return 0


@pytest.fixture
def long_file(tmp_path):
    p = tmp_path / "long.yaml"
    p.write_text(LONG)
    return p


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_the_loop_ends_cleanly(long_file, tmp_path, sig, code):
    out = tmp_path / "run"
    proc = start("run", str(long_file), "--out", str(out), "--no-report", "--quiet")
    wait_for(lambda: logged_rows(out / "timeseries.csv") >= 20, proc, "20 logged rows")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=LIMIT)
    assert proc.returncode == code, err
    assert "Traceback" not in err and "interrupted" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and m["signal"] == sig.name
    assert sig.name in m["message"]
    df = pd.read_csv(out / "timeseries.csv")
    # The true simulated time: at least the last logged row, and well short of the duration.
    assert df["time_s"].iloc[-1] - 0.011 <= m["sim_time_s"] < 60.0
    assert m["sim_time_s"] >= 0.19  # 20 rows at 100 Hz were on disk when the signal was sent
    assert "cap" in m["robots"] and "position_rms_m" in m["robots"]["cap"]
    assert not list(out.glob("*.tmp"))


def test_signal_during_the_build_leaves_metrics(long_file, tmp_path):
    out = tmp_path / "run"
    proc = start("run", str(long_file), "--out", str(out), "--no-report", "--quiet")
    # scenario.yaml is written once the handlers are installed, before the diagram is built.
    wait_for(lambda: (out / "scenario.yaml").exists(), proc, "scenario.yaml")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=LIMIT)
    assert proc.returncode == 143, err
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and m["signal"] == "SIGTERM"
    if m["sim_time_s"] == 0.0:
        assert "build" in m["message"]


def test_sigkill_keeps_a_readable_time_series(long_file, tmp_path):
    out = tmp_path / "run"
    proc = start("run", str(long_file), "--out", str(out), "--no-report", "--quiet")
    wait_for(lambda: logged_rows(out / "timeseries.csv") >= 20, proc, "20 logged rows")
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=LIMIT)
    run = load_run(out)
    assert len(run.timeseries) >= 20 and run.timeseries["time_s"].is_monotonic_increasing
    assert not (out / "metrics.json").exists()  # never a half-written one


def test_used_results_folder_is_refused_then_overwritten(long_file, tmp_path):
    out = tmp_path / "run"
    r = magdrake("run", str(long_file), "--out", str(out), "--duration", "0.05")
    assert r.returncode == 0, r.stderr
    assert (out / "report.html").is_file() and (out / "plots").is_dir()
    r = magdrake("run", str(long_file), "--out", str(out), "--duration", "0.05", "--no-report")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert str(out) in r.stderr and "--overwrite" in r.stderr and "not empty" in r.stderr
    r = magdrake("run", str(long_file), "--out", str(out), "--duration", "0.05", "--no-report", "--overwrite")
    assert r.returncode == 0, r.stderr
    # The old run's report and plots are gone: nothing of it stays beside the new time series.
    assert not (out / "report.html").exists() and not (out / "plots").exists()
    assert json.loads((out / "metrics.json").read_text())["status"] == "ok"


def test_overwrite_never_empties_a_folder_that_holds_no_results(long_file, tmp_path):
    out = tmp_path / "src"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    r = magdrake("run", str(long_file), "--out", str(out), "--duration", "0.05", "--overwrite")
    assert r.returncode == 2 and "refusing to empty" in r.stderr
    assert (out / "thesis.tex").read_text() == "precious"


def test_file_system_errors_name_the_path(long_file, tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    cases = [(a_file, "is a file"), (a_file / "inside", "Not a directory"),
             (tmp_path / ("n" * 300), "File name too long")]
    if os.path.isdir("/sys/kernel"):  # sysfs: creating a folder is not permitted, even for root
        cases.append((Path("/sys/kernel/magdrake-run"), "not permitted"))
    for path, reason in cases:
        r = magdrake("run", str(long_file), "--out", str(path), "--duration", "0.05", "--no-report")
        assert r.returncode == 2, (path, r.stderr)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
        assert reason in lines[0] and str(path)[:100] in lines[0], lines[0]


def test_results_folder_functions(tmp_path):
    assert safe_folder_name("../../x") == "x"
    assert safe_folder_name("a/b\\c d") == "a_b_c_d"
    assert safe_folder_name("..") == "run" and safe_folder_name("") == "run"
    assert len(safe_folder_name("y" * 10_000)) == MAX_NAME_LENGTH
    p = default_run_folder("../../etc/evil", root=tmp_path)
    assert p.parent == tmp_path and p.name.startswith("etc_evil-")
    prepare_results_folder(tmp_path / "new" / "deep")
    assert (tmp_path / "new" / "deep").is_dir()
    (tmp_path / "new" / "deep" / "metrics.json").write_text("{}")
    with pytest.raises(ResultsFolderError, match="not empty"):
        prepare_results_folder(tmp_path / "new" / "deep")


def test_leaving_the_workspace_ends_the_run(tmp_path):
    f = tmp_path / "fall.yaml"
    f.write_text(FALLING)
    out = tmp_path / "run"
    r = magdrake("run", str(f), "--out", str(out), "--no-report")
    assert r.returncode == 1, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "left_workspace" and "workspace_radius" in m["message"]
    assert [e["kind"] for e in m["events"]] == ["workspace"]
    # Free fall: |z| = g t^2 / 2 reaches 2 cm at t = sqrt(2 * 0.02 / 9.81) = 63.9 ms; the check
    # runs every 10th step (10 ms).
    assert 0.0639 <= m["sim_time_s"] <= 0.0639 + 0.011


def test_an_estimator_that_stops_updating_ends_the_run(tmp_path):
    """Sensors whose range (1 uT) is far below the capsule's field (~76 uT at 7 cm) saturate: after
    the first few samples the EKF uses no reading, and 0.5 s later the run ends as "estimator_stalled"."""
    out = tmp_path / "run"
    r = magdrake("run", "tracking_alone_stomach", "--out", str(out), "--no-report",
                 "--set", "sensors[0].saturation=1e-6")
    assert r.returncode == 1, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "estimator_stalled"
    stalls = [e for e in m["events"] if e["kind"] == "tracking_stalled"]
    assert len(stalls) == 1
    # The last logged update (rows used > 0), then 0.5 s at 200 Hz = 100 samples without one; the
    # log's 10 ms resolution and one 5 ms sample bound the difference.
    df = pd.read_csv(out / "timeseries.csv")
    t_last = df["time_s"][df["capsule.nis_dof"] > 0].max()
    assert t_last < 0.1  # the capsule's field saturates the array almost at once
    assert t_last + 0.5 - 0.011 <= stalls[0]["time"] <= t_last + 0.5 + 0.016
    assert m["sim_time_s"] < stalls[0]["time"] + 0.1


def _listening(pid: int) -> list:
    procs = [psutil.Process(pid)] + psutil.Process(pid).children(recursive=True)
    addrs = []
    for p in procs:
        try:
            conns = p.net_connections(kind="inet")
        except psutil.NoSuchProcess:
            continue
        addrs += [c.laddr for c in conns if c.status == psutil.CONN_LISTEN]
    return addrs


@pytest.mark.parametrize("host", [None, "0.0.0.0"])
def test_meshcat_listens_on_loopback_unless_told(long_file, tmp_path, host):
    out = tmp_path / "run"
    extra = ["--host", host] if host else []
    proc = start("run", str(long_file), "--out", str(out), "--meshcat", "--no-report", *extra)
    try:
        wait_for(lambda: logged_rows(out / "timeseries.csv") >= 2, proc, "the first logged rows")
        addrs = _listening(proc.pid)
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=LIMIT)
    assert addrs, "no listening socket found: the Meshcat server was not started?"
    ips = {a.ip for a in addrs}
    if host is None:
        assert ips <= {"127.0.0.1", "::1"}, ips
    else:
        assert "0.0.0.0" in ips, ips  # the check above would catch an exposed server
        assert "warning" in err.lower() and "network" in err.lower()
