"""Design studies: study files, sampling designs, sweeps on Dask (local cluster and a separately
started scheduler + worker), resume after interruption, optimisation, sweep plots."""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from magdrake.study import (StudyError, bundled_studies, extract_metric, load_study, parse_study_text,
                            study_variants, variant_id)
from magdrake.sweep import ResultsStore, SweepError, open_executor, run_sweep, sweep_main
from magdrake.sweep.results import result_columns
from magdrake.sweep.resume import verify_resumed_rows

# Six tiny variants: Helmholtz current x capsule mass, one mass invalid (two variants).
SWEEP = textwrap.dedent("""
    name: tiny
    base: demo_capsule_helmholtz
    overrides: ["simulation.duration=0.15"]
    parameters:
    - path: actuators[0].currents[0]
      values: [1.0, 3.0]
    - path: robots[0].mass
      values: [0.004, 0.006, -0.001]
    metrics: [robots.capsule.orientation_rms_deg, "robots.capsule.final_position_m[2]", realtime_factor]
""")
N_VARIANTS, N_INVALID = 6, 2


@pytest.fixture
def study_file(tmp_path):
    p = tmp_path / "tiny.yaml"
    p.write_text(SWEEP)
    return p


def _err(text):
    with pytest.raises(StudyError) as info:
        parse_study_text(textwrap.dedent(text), "s.yaml")
    return str(info.value)


# ---------------------------------------------------------------------------------------------
# Study files and designs (no simulation)
# ---------------------------------------------------------------------------------------------
def test_study_typed_load_and_grid():
    s = parse_study_text(SWEEP, "s.yaml")
    assert s.base == "demo_capsule_helmholtz" and s.sampling.method == "grid"
    vs = study_variants(s)
    assert len(vs) == N_VARIANTS
    combos = {(v.params["actuators[0].currents[0]"], v.params["robots[0].mass"]) for v in vs}
    assert combos == {(c, m) for c in (1.0, 3.0) for m in (0.004, 0.006, -0.001)}
    assert len({v.variant_id for v in vs}) == N_VARIANTS
    assert vs[0].overrides() == ["actuators[0].currents[0]=1.0", "robots[0].mass=0.004"]


def test_range_is_inclusive_linspace():
    s = parse_study_text(SWEEP.replace("values: [1.0, 3.0]", "range: [0.5, 2.0]\n  num: 4"), "s.yaml")
    levels = sorted({v.params["actuators[0].currents[0]"] for v in study_variants(s)})
    assert levels == pytest.approx([0.5, 1.0, 1.5, 2.0])


def test_path_aware_errors():
    msg = _err(SWEEP.replace("robots[0].mass", "robots[0].mas"))
    assert "s.yaml" in msg and "parameters[1].path" in msg and "did you mean 'mass'" in msg
    msg = _err(SWEEP.replace("actuators[0].currents[0]", "actuators[2].currents[0]"))
    assert "parameters[0].path" in msg and "no index 2" in msg
    msg = _err(SWEEP.replace("values: [1.0, 3.0]", "distribution: uniform\n  low: 1\n  high: 2"))
    assert "parameters[0]" in msg and "grid sampling needs values or a range" in msg
    msg = _err(SWEEP.replace("values: [1.0, 3.0]", "distribution: log-uniform\n  low: 0\n  high: 2"))
    assert "parameters[0].low: must be > 0" in msg
    msg = _err(SWEEP.replace("values: [1.0, 3.0]", "values: [1.0]\n  range: [0, 1]"))
    assert "parameters[0].values: give exactly one of values, range or distribution" in msg
    msg = _err(SWEEP.replace("name: tiny", "name: tiny\nsampling: {method: lhs}"))
    assert "sampling.samples" in msg
    msg = _err(SWEEP.replace("base: demo_capsule_helmholtz", "base: no_such_scenario"))
    assert "base:" in msg and "unknown scenario 'no_such_scenario'" in msg
    msg = _err(SWEEP.replace('"simulation.duration=0.15"', '"simulation.duration=-1"'))
    assert "base:" in msg and "simulation.duration: must be > 0.0" in msg
    msg = _err(SWEEP + "objective: {metric: robots.capsule.nothing}\n")
    assert "objective.metric" in msg and "neither in metrics" in msg
    assert "parameters[0]: an objective needs bounds" in msg
    msg = _err(SWEEP.replace("metrics: [", "metricz: ["))
    assert "metricz: unknown field (did you mean 'metrics'?)" in msg


def test_latin_hypercube_strata_and_log_uniform():
    """Latin hypercube (McKay et al. 1979): with n samples, each parameter's n values fall one in
    each of the n equal-probability strata of its distribution."""
    n = 12
    s = parse_study_text(textwrap.dedent(f"""
        base: demo_capsule_helmholtz
        parameters:
        - {{path: "actuators[0].currents[0]", distribution: uniform, low: 1.0, high: 4.0}}
        - {{path: "robots[0].angular_drag", distribution: log-uniform, low: 1.0e-7, high: 1.0e-5}}
        - {{path: environment.friction, distribution: normal, mean: 0.4, std: 0.05}}
        sampling: {{method: lhs, samples: {n}, seed: 3}}
    """), "s.yaml")
    vs = study_variants(s)
    assert len(vs) == n
    cur = np.array([v.params["actuators[0].currents[0]"] for v in vs])
    drag = np.array([v.params["robots[0].angular_drag"] for v in vs])
    fric = np.array([v.params["environment.friction"] for v in vs])
    assert sorted(np.floor((cur - 1.0) / 3.0 * n).astype(int)) == list(range(n))
    assert sorted(np.floor((np.log10(drag) + 7.0) / 2.0 * n).astype(int)) == list(range(n))
    from statistics import NormalDist

    u = np.array([NormalDist(0.4, 0.05).cdf(f) for f in fric])
    assert sorted(np.floor(u * n).astype(int)) == list(range(n))
    again = study_variants(s)
    assert [v.variant_id for v in again] == [v.variant_id for v in vs]  # seeded
    s.sampling.seed = 4
    assert {v.variant_id for v in study_variants(s)}.isdisjoint({v.variant_id for v in vs})


def test_random_sampling_within_bounds():
    s = parse_study_text(textwrap.dedent("""
        base: demo_capsule_helmholtz
        parameters:
        - {path: "actuators[0].currents[0]", range: [1.0, 2.0]}
        - {path: "actuators[0].helmholtz_turns[0]", values: [100, 200, 300]}
        sampling: {method: random, samples: 40, seed: 0}
    """), "s.yaml")
    vs = study_variants(s)
    cur = [v.params["actuators[0].currents[0]"] for v in vs]
    turns = {v.params["actuators[0].helmholtz_turns[0]"] for v in vs}
    assert all(1.0 <= c <= 2.0 for c in cur) and turns == {100, 200, 300}


def test_variant_id_is_stable_and_order_free():
    a = variant_id({"robots[0].mass": 0.004, "actuators[0].currents[0]": 1.0})
    assert a == variant_id({"actuators[0].currents[0]": 1.0, "robots[0].mass": 0.004})
    assert a == variant_id({"actuators[0].currents[0]": np.float64(1.0), "robots[0].mass": 0.004})
    assert a != variant_id({"actuators[0].currents[0]": 1.0, "robots[0].mass": 0.0041})
    assert len(a) == 12 and int(a, 16) >= 0


def test_extract_metric():
    m = {"realtime_factor": 2.0, "robots": {"capsule": {"final_position_m": [1, 2, 3]}}}
    assert extract_metric(m, "realtime_factor") == 2.0
    assert extract_metric(m, "robots.capsule.final_position_m[2]") == 3
    assert extract_metric(m, "robots.capsule.final_position_m[5]") is None
    assert extract_metric(m, "robots.other.position_rms_m") is None


def test_bundled_studies_load():
    names = bundled_studies()
    assert {"capsule_arm_magnet_moment", "demo_helmholtz_current", "demo_capsule_lhs", "demo_min_current"} <= set(names)
    for name in names:
        s = load_study(name)
        assert s.metrics and s.parameters
        if s.objective is None:
            assert 1 <= len(study_variants(s)) <= 50


def test_store_drops_a_line_cut_by_a_kill(tmp_path):
    s = parse_study_text(SWEEP, "s.yaml")
    cols, kinds = result_columns(s)
    store = ResultsStore(tmp_path, cols, kinds)
    store.open()
    store.add({"variant_id": "aaaaaaaaaaaa", "status": "ok", "batch": 0, "wall_time_s": 1.5,
               "metric:realtime_factor": 2.5})
    store.close()
    with open(tmp_path / "results.csv", "a") as fh:
        fh.write("bbbbbbbbbbbb,ok,,sweep,0,1.2")  # an interrupted write: a short last line
    rows = ResultsStore(tmp_path, cols, kinds).load()
    assert list(rows) == ["aaaaaaaaaaaa"]
    assert rows["aaaaaaaaaaaa"]["metric:realtime_factor"] == 2.5


# ---------------------------------------------------------------------------------------------
# Sweeps that run
# ---------------------------------------------------------------------------------------------
def _check_results(out: Path, n_rows: int):
    """Rows, statuses and files; each row agrees with its own run folder."""
    df = pd.read_parquet(out / "results.parquet")
    csv = pd.read_csv(out / "results.csv")
    assert len(df) == n_rows == len(csv) and df["variant_id"].is_unique
    assert sorted(df["variant_id"]) == sorted(csv["variant_id"])
    for _, r in df.iterrows():
        mass = r["param:robots[0].mass"]
        if mass < 0:
            assert r["status"] == "invalid"
            assert "robots[0].mass: must be > 0.0 kg, got -0.001" in r["message"]
            assert r["run_dir"] == "" and np.isnan(r["metric:realtime_factor"])
            continue
        assert r["status"] == "ok", r["message"]
        run = out / r["run_dir"]
        assert (run / "timeseries.csv").is_file()
        scen = yaml.load((run / "scenario.yaml").read_text(), Loader=_TagBlindLoader)
        assert scen["robots"][0]["mass"] == mass  # the override reached the worker's scenario
        assert scen["actuators"][0]["currents"][0] == r["param:actuators[0].currents[0]"]
        assert scen["simulation"]["duration"] == 0.15
        m = json.loads((run / "metrics.json").read_text())
        assert r["metric:robots.capsule.orientation_rms_deg"] == m["robots"]["capsule"]["orientation_rms_deg"]
        assert r["metric:robots.capsule.final_position_m[2]"] == m["robots"]["capsule"]["final_position_m"][2]
        assert r["wall_time_s"] > 0
    return df


class _TagBlindLoader(yaml.SafeLoader):
    """Reads scenario.yaml as plain data (``!CapsuleRobot`` mappings as mappings)."""


_TagBlindLoader.add_multi_constructor("!", lambda loader, suffix, node: loader.construct_mapping(node, deep=True))


class Stop(Exception):
    pass


def test_sweep_local_cluster_interrupt_and_resume(study_file, tmp_path):
    out = tmp_path / "out"
    study = load_study(str(study_file))
    seen = []

    def stop_after_three(row):
        seen.append(row["variant_id"])
        if len(seen) == 3:
            raise Stop()

    with pytest.raises(Stop):
        run_sweep(study, out, workers=2, on_row=stop_after_three, log=lambda *_: None)
    part = pd.read_parquet(out / "results.parquet")
    assert sorted(part["variant_id"]) == sorted(seen)
    mtimes = {r["variant_id"]: (out / r["run_dir"] / "metrics.json").stat().st_mtime_ns
              for _, r in part.iterrows() if r["run_dir"]}

    with pytest.raises(SweepError, match="--resume"):
        run_sweep(study, out, workers=2, log=lambda *_: None)
    summary = run_sweep(study, out, workers=2, resume=True, log=lambda *_: None)
    assert (summary.total, summary.skipped, summary.executed) == (N_VARIANTS, 3, N_VARIANTS - 3)
    assert summary.statuses == {"ok": N_VARIANTS - N_INVALID, "invalid": N_INVALID}
    assert "local Dask cluster, 2 worker" in summary.executor and "127.0.0.1" in summary.executor
    for vid, t in mtimes.items():  # the finished variants were not run again
        assert (out / "runs" / vid / "metrics.json").stat().st_mtime_ns == t
    df = _check_results(out, N_VARIANTS)
    first = df["variant_id"].isin(seen)
    per_session = [set(df.loc[sel & (df["status"] == "ok"), "worker"]) for sel in (first, ~first)]
    assert all(1 <= len(w) <= 2 for w in per_session)  # two worker processes per local cluster
    assert f"{socket.gethostname()}:{os.getpid()}" not in set.union(*per_session)

    again = run_sweep(study, out, workers=2, resume=True, log=lambda *_: None)
    assert (again.executed, again.skipped, again.executor) == (0, N_VARIANTS, "")


def test_killed_sweep_keeps_rows_and_resumes(study_file, tmp_path):
    """A sweep killed with SIGKILL (no clean-up at all) keeps its finished rows in results.csv."""
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "magdrake.sweep", str(study_file), "--workers", "0",
                             "--out", str(out), "--no-plots", "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "results.csv").is_file() and len((out / "results.csv").read_text().splitlines()) >= 3:
                break  # the header and at least two rows (one of them multi-line if invalid)
            time.sleep(0.02)
        assert proc.poll() is None, f"the sweep ended before it could be killed: {proc.stderr.read()}"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    kept = pd.read_csv(out / "results.csv", keep_default_na=False)
    assert 1 <= len(kept) < N_VARIANTS
    # a row of a crashed worker is not "done": the resumed sweep runs that variant again
    kept.loc[0, "status"] = "crashed"
    kept.to_csv(out / "results.csv", index=False)
    summary = run_sweep(load_study(str(study_file)), out, workers=0, resume=True, log=lambda *_: None)
    assert summary.skipped == len(kept) - 1 and summary.executed == N_VARIANTS - len(kept) + 1
    assert summary.statuses == {"ok": N_VARIANTS - N_INVALID, "invalid": N_INVALID}
    _check_results(out, N_VARIANTS)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, procs, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for p in procs:
            if p.poll() is not None:
                raise RuntimeError(f"a dask process ended early: {p.stderr.read().decode()[-2000:]}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise TimeoutError(f"no Dask scheduler on 127.0.0.1:{port} after {timeout} s")


def _dask_cli():
    exe = Path(sys.executable).with_name("dask")
    return str(exe) if exe.is_file() else shutil.which("dask")


def test_sweep_on_separately_started_scheduler_and_worker(study_file, tmp_path):
    """The cluster path: a real `dask scheduler` and `dask worker` as separate processes on loopback."""
    dask = _dask_cli()
    if dask is None:
        pytest.skip("the dask command line (dask[distributed]) is not installed")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = []
    try:
        procs.append(subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                       "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        _wait_port(port, procs)
        procs.append(subprocess.Popen([dask, "worker", address, "--nworkers", "2", "--nthreads", "1",
                                       "--host", "127.0.0.1", "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.PIPE))
        out = tmp_path / "out"
        rc = sweep_main([str(study_file), "--scheduler", address, "--out", str(out), "--no-plots", "--quiet"])
        assert rc == 0
        df = _check_results(out, N_VARIANTS)
        workers = set(df.loc[df["status"] == "ok", "worker"])
        assert workers and f"{socket.gethostname()}:{os.getpid()}" not in workers
        meta = json.loads((out / "sweep.json").read_text())
        assert meta["fingerprint"]["overrides"] == ["simulation.duration=0.15"]
        # resume against the same scheduler: nothing left to run
        assert sweep_main([str(study_file), "--scheduler", address, "--out", str(out), "--resume",
                           "--no-plots", "--quiet"]) == 0
        assert len(pd.read_csv(out / "results.csv")) == N_VARIANTS
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in reversed(procs):
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


# ---------------------------------------------------------------------------------------------
# Listening sockets of a local cluster
# ---------------------------------------------------------------------------------------------
def _listening() -> set:
    """(ip, port) of every listening TCP socket of this process and its children (the workers)."""
    psutil = pytest.importorskip("psutil")  # a dependency of distributed
    me = psutil.Process()
    found = set()
    for proc in [me] + me.children(recursive=True):
        try:
            conns = proc.net_connections(kind="tcp")
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        found |= {(c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN}
    return found


def _is_loopback(ip: str) -> bool:
    import ipaddress

    a = ipaddress.ip_address(ip.split("%")[0])
    return (a.ipv4_mapped or a).is_loopback if a.version == 6 else a.is_loopback


def _cluster_ports(client) -> set:
    """Ports the scheduler reports: its own, its dashboard, each worker's, nanny's and HTTP port."""
    from urllib.parse import urlparse

    info = client.scheduler_info()
    ports = {urlparse(info["address"]).port, *info["services"].values()}
    for addr, w in info["workers"].items():
        ports |= {urlparse(addr).port, urlparse(w["nanny"]).port, *w.get("services", {}).values()}
    return ports


def test_local_cluster_listens_on_loopback_only_unless_host_is_given():
    """Every listening socket of a local sweep cluster (scheduler, dashboard, nanny, worker and its
    HTTP port) is on loopback; with host=0.0.0.0 the same scan finds them on 0.0.0.0, so it would
    catch a socket that escapes loopback (as the dashboard did with dashboard_address=':0')."""
    with open_executor(workers=1, log=lambda *_: None) as ex:
        ports = _cluster_ports(ex.client)
        sockets = _listening()
        assert len(ports) >= 5 and ports <= {port for _, port in sockets}  # the scan sees the cluster
        assert [s for s in sockets if not _is_loopback(s[0])] == []
    with open_executor(workers=1, log=lambda *_: None, host="0.0.0.0") as ex:
        ports = _cluster_ports(ex.client)
        exposed = {port for ip, port in _listening() if not _is_loopback(ip)}
        assert ports <= exposed
    with pytest.raises(SweepError, match="--host applies to the local Dask cluster only"):
        with open_executor(workers=0, host="0.0.0.0"):
            pass


def test_sweep_host_option(study_file, tmp_path, monkeypatch, capsys):
    """--host reaches run_sweep (and so the cluster) with a warning on stderr; loopback needs none;
    a host this machine cannot listen on, or --host without a local cluster, is a one-line error."""
    import magdrake.sweep.cli as sweep_cli
    from magdrake.sweep import SweepSummary

    seen = {}

    def fake_run_sweep(study, out, **kw):
        seen.update(kw)
        return SweepSummary(out_dir=Path(out), executor="fake")

    monkeypatch.setattr(sweep_cli, "run_sweep", fake_run_sweep)
    args = [str(study_file), "--out", str(tmp_path / "out"), "--no-plots", "--quiet"]
    assert sweep_main(args + ["--host", "0.0.0.0"]) == 0 and seen["host"] == "0.0.0.0"
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "warning: --host 0.0.0.0" in err and "reachable from the network" in err
    assert sweep_main(args + ["--host", "127.0.0.1"]) == 0 and seen["host"] == "127.0.0.1"
    assert capsys.readouterr().err == ""
    assert sweep_main(args) == 0 and seen["host"] is None  # the default: loopback (open_executor)
    for extra, expected in ((["--host", "0.0.0.0", "--workers", "0"], "--host applies to the local Dask cluster"),
                            (["--host", "0.0.0.0", "--scheduler", "tcp://127.0.0.1:1"], "not with --scheduler"),
                            (["--host", "203.0.113.77"], "--host 203.0.113.77: cannot listen on that address")):
        seen.clear()
        assert sweep_main(args + extra) == 2 and not seen
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and expected in err, err


# ---------------------------------------------------------------------------------------------
# Resume: stored variants are checked against their run folders; damaged files are errors
# ---------------------------------------------------------------------------------------------
SMALL = textwrap.dedent("""
    name: small
    base: demo_capsule_helmholtz
    overrides: ["simulation.duration=0.15"]
    parameters:
    - path: actuators[0].currents[0]
      values: [1.0, 3.0]
    - path: robots[0].mass
      values: [0.004, 0.006]
    metrics: [robots.capsule.orientation_rms_deg, "robots.capsule.final_position_m[2]", realtime_factor]
""")


def test_resume_reruns_variants_whose_run_folder_disagrees(tmp_path):
    """The real resume path: a garbage metrics.json, a metrics.json whose value differs from
    results.csv and a scenario.yaml that does not hold the variant's override each make that
    variant run again, with one line naming it and why; the untouched variant is skipped."""
    (tmp_path / "small.yaml").write_text(SMALL)
    study = load_study(str(tmp_path / "small.yaml"))
    out = tmp_path / "out"
    run_sweep(study, out, workers=0, log=lambda *_: None)
    ids = {(v.params["actuators[0].currents[0]"], v.params["robots[0].mass"]): v.variant_id
           for v in study_variants(study)}
    garbage, changed, moved, intact = ids[(1.0, 0.004)], ids[(1.0, 0.006)], ids[(3.0, 0.004)], ids[(3.0, 0.006)]
    (out / "runs" / garbage / "metrics.json").write_bytes(b"\x00\x01 not json {")
    m = json.loads((out / "runs" / changed / "metrics.json").read_text())
    m["robots"]["capsule"]["orientation_rms_deg"] += 1.0
    (out / "runs" / changed / "metrics.json").write_text(json.dumps(m))
    scen = out / "runs" / moved / "scenario.yaml"
    assert "mass: 0.004\n" in scen.read_text()
    scen.write_text(scen.read_text().replace("mass: 0.004\n", "mass: 0.0045\n"))
    t_intact = (out / "runs" / intact / "metrics.json").stat().st_mtime_ns

    lines = []
    summary = run_sweep(study, out, workers=0, resume=True, log=lines.append)
    msgs = [ln for ln in lines if ln.startswith("resume: variant")]
    assert len(msgs) == 3 and all("\n" not in ln and ln.endswith("; running it again") for ln in msgs)
    assert any(garbage in ln and "metrics.json does not parse" in ln for ln in msgs), msgs
    assert any(changed in ln and "orientation_rms_deg" in ln and "results.csv" in ln for ln in msgs), msgs
    assert any(moved in ln and "scenario.yaml has robots[0].mass = 0.0045, the study sets 0.004" in ln
               for ln in msgs), msgs
    assert (summary.executed, summary.skipped, summary.statuses) == (3, 1, {"ok": 4})
    assert (out / "runs" / intact / "metrics.json").stat().st_mtime_ns == t_intact
    _check_results(out, 4)  # the re-run rows agree with their (rewritten) run folders
    lines.clear()
    again = run_sweep(study, out, workers=0, resume=True, log=lines.append)
    assert again.executed == 0 and not [ln for ln in lines if ln.startswith("resume: variant")]

    # the other side: a results.csv value that its run folder does not back up
    from magdrake.sweep.tasks import SweepContext

    cols, kinds = result_columns(study)
    ctx = SweepContext(study, out)
    for column, value, why in (("metric:realtime_factor", 123.0, "metrics.json has realtime_factor"),
                               ("metric:robots.capsule.orientation_rms_deg", None, "orientation_rms_deg"),
                               ("param:robots[0].mass", 0.005, "param:robots[0].mass = 0.005"),
                               ("run_dir", f"runs/{garbage}", "run folder"),
                               ("status", "invalid", "records a run"),
                               ("status", "diverged", "has status 'ok', results.csv 'diverged'")):
        store = ResultsStore(out, cols, kinds)
        store.load()
        store.rows[intact][column] = value
        lines.clear()
        assert verify_resumed_rows(store, study, ctx, lines.append) == [intact], column
        assert len(lines) == 1 and intact in lines[0] and why in lines[0], lines
        assert sorted(store.rows) == sorted(set(ids.values()) - {intact})
    store = ResultsStore(out, cols, kinds)  # float text round-off is not a difference
    store.load()
    store.rows[intact]["metric:realtime_factor"] *= 1 + 1e-12
    assert verify_resumed_rows(store, study, ctx, lines.append) == []


def _journal(out: Path) -> Path:
    """A results folder with one stored row (no simulation)."""
    s = parse_study_text(SWEEP, "s.yaml")
    cols, kinds = result_columns(s)
    store = ResultsStore(out, cols, kinds)
    out.mkdir(parents=True, exist_ok=True)
    store.open()
    store.add({"variant_id": "aaaaaaaaaaaa", "status": "ok", "message": "", "source": "sweep", "batch": 0,
               "wall_time_s": 1.5, "run_dir": "runs/aaaaaaaaaaaa", "metric:realtime_factor": 2.5})
    store.close()
    return out / "results.csv"


def _edit(path: Path, old: bytes, new: bytes) -> bytes:
    data = path.read_bytes()
    assert old in data
    return data.replace(old, new, 1)


@pytest.mark.parametrize("name, damage, expected", [
    ("results.csv", lambda p: _edit(p, b"ok", b"\xff\xfe"), "results.csv: not UTF-8 text (byte"),
    ("results.csv", lambda p: b"hello world\nnot a table\n", "line 1 is not a results header"),
    ("results.csv", lambda p: p.read_bytes()[:14], "line 1, the header, is cut off"),
    ("results.csv", lambda p: p.read_bytes().replace(b"\r\n", b"\r\nxyz,ok\r\n", 1),
     "line 2 has 2 fields, the header"),
    ("results.csv", lambda p: _edit(p, b",1.5,", b",abc,"), "line 2, column wall_time_s: 'abc' is not a number"),
    ("results.csv", lambda p: _edit(p, b",ok,", b",okk,"), "line 2: status 'okk' is not one of ok, diverged"),
    ("results.csv", lambda p: _edit(p, b",sweep,", b',"swe"ep,'), "line 2 is not CSV"),
    ("sweep.json", lambda p: b'{"study": "\xff"}', "sweep.json is not UTF-8 text"),
    ("sweep.json", lambda p: b'{"study": "tiny", "fingerprint": {', "sweep.json does not parse (Expecting"),
    ("sweep.json", lambda p: b"[]", "sweep.json is not a JSON object with a fingerprint object"),
])
def test_damaged_results_folder_is_a_one_line_error(study_file, tmp_path, capsys, name, damage, expected):
    """A damaged results.csv or sweep.json stops --resume with exit 2 and one line that names the
    file, says what was expected and how to go on; the folder is left as it was."""
    out = tmp_path / "out"
    _journal(out)
    (out / "sweep.json").write_text(json.dumps({"study": "tiny", "fingerprint": {}}))
    path = out / name
    path.write_bytes(damage(path))
    before = {f.name: f.read_bytes() for f in out.iterdir() if f.is_file()}
    rc = sweep_main([str(study_file), "--out", str(out), "--resume", "--workers", "0", "--no-plots", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"magdrake sweep: error: {path}") and expected in err, err
    assert "expected the " in err and "without --resume into a new --out" in err, err
    assert {f.name: f.read_bytes() for f in out.iterdir() if f.is_file()} == before


def test_store_drops_only_a_cut_last_line(tmp_path):
    """A kill can cut the journal's last line anywhere: inside a UTF-8 character, inside a quoted
    (multi-line) message, or before its line end; that line alone is dropped and reported."""
    path = _journal(tmp_path)
    s = parse_study_text(SWEEP, "s.yaml")
    cols, kinds = result_columns(s)
    full = path.read_bytes()
    for tail in ("bbbbbbbbbbbb,invalid,\"robots[0].mass: must be é".encode()[:-1],  # mid-character
                 b'bbbbbbbbbbbb,invalid,"two\r\nlines',  # an open quote
                 full.splitlines(keepends=True)[1].rstrip(b"\r\n").replace(b"aaaa", b"bbbb", 3)):  # no line end
        path.write_bytes(full + tail)
        store = ResultsStore(tmp_path, cols, kinds)
        assert list(store.load()) == ["aaaaaaaaaaaa"] and store.cut_line[0] == 3, tail
    path.write_bytes(full)
    store = ResultsStore(tmp_path, cols, kinds)
    assert list(store.load()) == ["aaaaaaaaaaaa"] and store.cut_line is None


OPT = textwrap.dedent("""
    name: tiny_opt
    base: demo_capsule_helmholtz
    overrides: ["simulation.duration=0.15"]
    parameters:
    - {path: "actuators[0].currents[0]", range: [0.3, 5.0]}
    metrics: [robots.capsule.orientation_rms_deg]
    objective:
      metric: "actuators[0].currents[0]"
      sense: minimize
      constraints: [{metric: robots.capsule.orientation_rms_deg, max: 24.0}]
      optimizer: {maxiter: 1, popsize: 5, seed: 2}
""")


def test_optimisation_through_dask_batches(tmp_path):
    """Differential evolution whose generations run as batches on a 2-worker local cluster."""
    (tmp_path / "opt.yaml").write_text(OPT)
    study = load_study(str(tmp_path / "opt.yaml"))
    out = tmp_path / "out"
    summary = run_sweep(study, out, workers=2, log=lambda *_: None)
    o = json.loads((out / "optimum.json").read_text())
    df = pd.read_parquet(out / "results.parquet")
    assert (df["source"] == "optimizer").all() and set(df["batch"]) == {0, 1}
    assert (df["batch"] == 0).sum() == 5  # the initial population: one batch
    assert summary.executed == len(df) and o["nfev"] == 10 and len(df) <= 10
    # the penalty follows the constraint on the recorded metric
    over = df["metric:robots.capsule.orientation_rms_deg"] > 24.0
    assert (df.loc[over, "energy"] >= 1e9).all() and not df.loc[over, "feasible"].any()
    feasible = df[df["feasible"]]
    assert len(feasible) and np.allclose(feasible["energy"], feasible["param:actuators[0].currents[0]"])
    # the optimum is the best feasible evaluation (differential evolution keeps the best member)
    assert o["feasible"] and o["energy"] == pytest.approx(feasible["energy"].min())
    best = df.set_index("variant_id").loc[o["variant_id"]]
    assert best["metric:robots.capsule.orientation_rms_deg"] <= 24.0
    # a resumed optimisation proposes the same points (seeded) and runs none of them again
    again = run_sweep(study, out, workers=0, resume=True, log=lambda *_: None)
    assert again.executed == 0 and json.loads((out / "optimum.json").read_text())["variant_id"] == o["variant_id"]


# ---------------------------------------------------------------------------------------------
# Plots
# ---------------------------------------------------------------------------------------------
def _brute_pareto(v):
    keep = []
    for i in range(len(v)):
        dominated = any(all(v[j] <= v[i]) and any(v[j] < v[i]) for j in range(len(v)) if j != i)
        keep.append(not dominated)
    return np.array(keep)


def test_pareto_mask():
    from magdrake.analysis.sweep_plots import pareto_mask

    v = np.array([[1.0, 5.0], [2.0, 3.0], [3.0, 3.0], [4.0, 1.0], [2.0, 3.0], [5.0, 5.0], [np.nan, 0.0]])
    assert pareto_mask(v).tolist() == [True, True, False, True, True, False, False]
    assert pareto_mask(v, ("max", "max")).tolist() == [False, False, False, False, False, True, False]
    rng = np.random.default_rng(0)
    w = rng.random((60, 2))
    assert (pareto_mask(w) == _brute_pareto(w)).all()
    assert (pareto_mask(w, ("min", "max")) == _brute_pareto(w * [1, -1])).all()


def test_sweep_plots_label_units(tmp_path):
    from magdrake.analysis.sweep_plots import (plot_metric_map, plot_metric_vs_parameter, plot_pareto_front,
                                               study_units, write_sweep_plots)

    study = parse_study_text(SWEEP, "s.yaml")
    rng = np.random.default_rng(1)
    rows = []
    for v in study_variants(study):
        ok = v.params["robots[0].mass"] > 0
        rows.append({"variant_id": v.variant_id, "status": "ok" if ok else "invalid", "source": "sweep",
                     "param:actuators[0].currents[0]": v.params["actuators[0].currents[0]"],
                     "param:robots[0].mass": v.params["robots[0].mass"],
                     "metric:robots.capsule.orientation_rms_deg": rng.random() * 20 if ok else np.nan,
                     "metric:robots.capsule.final_position_m[2]": rng.random() * 0.01 if ok else np.nan,
                     "metric:realtime_factor": 1.0 if ok else np.nan})
    df = pd.DataFrame(rows)
    units = study_units(study)
    assert units["param:actuators[0].currents[0]"] == "A" and units["param:robots[0].mass"] == "kg"
    ax = plot_metric_vs_parameter(df, "actuators[0].currents[0]", "robots.capsule.orientation_rms_deg",
                                  group_by="robots[0].mass", units=units)
    assert ax.get_xlabel() == "actuators[0].currents[0] [A]"
    assert ax.get_ylabel() == "robots.capsule.orientation_rms_deg [deg]"
    ax = plot_metric_map(df, "actuators[0].currents[0]", "robots[0].mass", "realtime_factor", units=units)
    assert ax.get_ylabel() == "robots[0].mass [kg]"
    ax = plot_pareto_front(df, "robots.capsule.orientation_rms_deg", "robots.capsule.final_position_m[2]")
    assert ax.get_ylabel().startswith("robots.capsule.final_position_m[2] [m]")
    files = write_sweep_plots(df, study, tmp_path / "plots")
    assert files and all(f.is_file() and f.stat().st_size > 1000 for f in files)
