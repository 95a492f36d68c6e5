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
from magdrake.sweep import ResultsStore, SweepError, result_columns, run_sweep, sweep_main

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
