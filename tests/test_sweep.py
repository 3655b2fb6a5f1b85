"""Sweeps on Dask: the plan, the statistics against known answers, resuming, Ctrl-C, and a tcp cluster
that loses a worker mid-sweep yet gives the same tables as the local cluster."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from noisesel.errors import ConfigError
from noisesel.study.sweep import make_plan, parse_grid, parse_seeds
from noisesel.study.sweep.runs import WALL_COLUMNS, execute
from noisesel.study.sweep.tables import cell_stats, comparisons, run_rows

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "configs" / "paper.toml"
NOISESEL = [sys.executable, "-m", "noisesel.cli"]
# short runs that still hold a noise step (at 0.6 s, from the schedule below)
_R0 = "[[0.01, 0.01, 0.01], [0.01, 0.01, 0.01], [0.01, 0.08, 0.08], [0.03, 0.03, 0.03]]"
_R1 = "[[0.01, 0.3, 0.01], [0.01, 0.01, 0.01], [1.0, 0.08, 0.08], [0.03, 0.03, 0.03]]"
_R2 = "[[0.3, 0.3, 0.01], [0.01, 0.01, 0.01], [0.01, 0.08, 0.08], [0.03, 0.03, 0.03]]"
SHORT = ["--set", "simulation.duration=0.8",
         "--set", f"noise.schedule=[{{t = 0.0, R = {_R0}}}, {{t = 0.6, R = {_R1}}}, {{t = 0.7, R = {_R2}}}]"]


def _sets(args: list[str]) -> dict:
    import tomllib

    out = {}
    for k, v in zip(args[::2], args[1::2]):
        assert k == "--set"
        key, raw = v.split("=", 1)
        out[key] = tomllib.loads(f"v = {raw}")["v"]
    return out


def _cli(*args, cwd=None, timeout=600) -> subprocess.CompletedProcess:
    env = dict(os.environ, COLUMNS="200")
    return subprocess.run([*NOISESEL, *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env,
                          timeout=timeout)


def _model_columns(path: Path) -> list[dict]:
    """runs.csv without the columns that measure the machine."""
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k not in WALL_COLUMNS} for row in csv.DictReader(f)]


# ---------------------------------------------------------------- the plan
@pytest.mark.parametrize("item,values", [
    ("controller.kappa=4,8", [4, 8]),
    ("selection.xi=[0.1,0.1,0.1],[0.2, 0.2, 0.2]", [[0.1, 0.1, 0.1], [0.2, 0.2, 0.2]]),
    ("selection.kind=noise-threshold,all-neighbors", ["noise-threshold", "all-neighbors"]),
    ('output.dir="a,b","c"', ["a,b", "c"]),
    ("estimator.ukf.integrator=heun, rk4", ["heun", "rk4"]),
])
def test_grid_values_are_toml_or_words(item, values):
    key = item.split("=")[0]
    assert parse_grid([item]) == {key: values}


def test_the_plan_is_the_product_of_grid_seeds_and_variants_and_dedupes():
    grid = parse_grid(["controller.kappa=4,8", "selection.xi=[0.1,0.1,0.1],[0.2,0.2,0.2]"])
    plan = make_plan(PAPER, [1, 2, 3], grid, _sets(SHORT))
    assert len(plan.runs) == 2 * 2 * 3 * 2
    assert plan.variants == ["with-selection", "without-selection"]
    # without selection, xi does not enter the run: those cells share one run per kappa and seed
    assert len(plan.unique()) == 2 * 2 * 3 + 2 * 3
    again = make_plan(PAPER, [1, 2, 3], grid, _sets(SHORT))
    assert [r.key for r in again.runs] == [r.key for r in plan.runs]
    assert len({r.key for r in plan.runs if r.variant == "with-selection"}) == 12


def test_the_key_is_the_content_not_the_place_or_the_output(tmp_path):
    """The same scenario from another folder (a copy of the URDF), with other output settings and
    thread counts, has the same key; another seed or value has another."""
    urdf = tmp_path / "omni.urdf"
    shutil.copy(ROOT / "urdf" / "phantom_omni.urdf", urdf)
    text = PAPER.read_text().replace('"../urdf/phantom_omni.urdf"', json.dumps(str(urdf)))
    text = text.replace("decimation = 1 ", "decimation = 7 ")
    (tmp_path / "copy.toml").write_text(text)
    a = make_plan(PAPER, [1, 2], None, {"robot.threads": 2})
    b = make_plan(tmp_path / "copy.toml", [1, 2])
    assert [r.key for r in a.runs] == [r.key for r in b.runs]
    c = make_plan(PAPER, [1, 2], None, {"controller.kappa": 9})
    assert not {r.key for r in a.runs} & {r.key for r in c.runs}
    assert len({r.key for r in a.runs}) == 4


def test_a_cell_that_fails_validation_is_named_before_anything_runs():
    with pytest.raises(ConfigError) as info:
        make_plan(PAPER, [1], parse_grid(["controller.kappa=4,-1", "estimator.window=50,100"]))
    text = str(info.value)
    assert "grid cell controller.kappa=-1, estimator.window=50" in text and "controller.kappa" in text


@pytest.mark.parametrize("item,match", [
    ("kappa", "KEY=V1"), ("=1", "dotted config path"), ("controller.kappa=", "empty value"),
    ("controller.kappa=1,,2", "empty value"), ("controller.kappa=1,1", "listed twice"),
    ("simulation.seed=1,2", "--seeds"),
])
def test_bad_grid_items(item, match):
    with pytest.raises(ConfigError, match="--grid") as info:
        parse_grid([item])
    assert match in str(info.value)


# ---------------------------------------------------------------- one run
def test_a_diverging_run_is_a_record_not_an_exception():
    plan = make_plan(PAPER, [1], None, {"controller.kappa": 1e6, **_sets(SHORT)}, ["with-selection"])
    rec = execute(plan.runs[0].toml, plan.runs[0].source)
    assert rec["status"] == "diverged" and "singular" in rec["error"] and rec["metrics"] == {}


def test_a_run_record_has_every_agent_and_the_detection_delays():
    plan = make_plan(PAPER, [1], None, _sets(SHORT), ["with-selection"])
    rec = execute(plan.runs[0].toml, plan.runs[0].source)
    assert rec["status"] == "ok" and rec["engine"] == "native"
    m = rec["metrics"]
    assert {f"rms_all_a{a}_j{j}" for a in range(1, 5) for j in range(1, 4)} <= set(m)
    assert {"rms_0-0.6s_a2_j1", "rms_0.6-0.7s_a2_j1", "rms_0.7-0.8s_a2_j1"} <= set(m)
    # agent 3 joint 1 steps up to 1.0 at 0.6 s (xi = 0.2): the window estimator sees it within 0.1 s
    assert 0 < m["delay_a3_j1_up_0.6s"] < 0.1
    assert m["selection_flips"] >= 1 and m["missed_detections"] >= 0
    assert rec["focus_agents"] == [2]


# ---------------------------------------------------------------- statistics against known answers
def _synthetic(values_a, values_b, status_b=None):
    seeds = list(range(1, len(values_a) + 1))
    manifest = {"grid": {"controller.kappa": [4]}, "variants": ["a", "b"], "seeds": seeds, "runs": []}
    records = {}
    for v, vals, status in (("a", values_a, None), ("b", values_b, status_b)):
        for s, x in zip(seeds, vals):
            key = f"{v}{s}"
            manifest["runs"].append({"key": key, "cell": {"controller.kappa": 4}, "seed": s, "variant": v})
            st = (status or {}).get(s, "ok")
            records[key] = {"status": st, "error": "", "engine": "native", "wall_time_s": 1.0,
                            "real_time_factor": 2.0, "metrics": {} if st != "ok" else {"e": x, "c": 3.0}}
    return manifest, records


def test_cell_statistics_and_paired_tests_match_numpy_and_scipy():
    from scipy.stats import wilcoxon

    rng = np.random.default_rng(5)
    a = rng.normal(1.0, 0.2, 12)
    b = a + rng.normal(0.3, 0.1, 12)
    manifest, records = _synthetic(a, b, status_b={12: "diverged"})
    rows, cols, metrics = run_rows(manifest, records)
    assert metrics == ["e", "c"] and len(rows) == 24
    stats = {(s["variant"], s["metric"]): s for s in cell_stats(manifest, rows, metrics)[0]}
    ea, eb = stats[("a", "e")], stats[("b", "e")]
    assert ea["n"] == 12 and eb["n"] == 11 and eb["not_ok"] == 1
    assert ea["mean"] == pytest.approx(a.mean(), rel=1e-12) and ea["std"] == pytest.approx(a.std(ddof=1), rel=1e-12)
    assert ea["ci95_low"] < a.mean() < ea["ci95_high"]
    # a 95 % interval of a mean of 12 samples is near 2 standard errors each side
    half = (ea["ci95_high"] - ea["ci95_low"]) / 2
    assert 0.6 < half / (1.96 * a.std(ddof=1) / math.sqrt(12)) < 1.4
    c = stats[("a", "c")]
    assert (c["mean"], c["ci95_low"], c["ci95_high"], c["std"]) == (3.0, 3.0, 3.0, 0.0)
    comp = {s["metric"]: s for s in comparisons(manifest, rows, metrics)[0]}["e"]
    d = a[:11] - b[:11]
    assert comp["n"] == 11 and comp["mean_diff"] == pytest.approx(d.mean(), rel=1e-12)
    assert comp["wilcoxon_p"] == pytest.approx(wilcoxon(d).pvalue, rel=1e-12)
    assert comp["a_lower"] == int((d < 0).sum()) and comp["b_lower"] == int((d > 0).sum()) and comp["diff_ci95_high"] < 0
    assert comp["ratio_b_over_a"] == pytest.approx(b[:11].mean() / a[:11].mean(), rel=1e-12)
    # the same records give the same table, bit for bit (the bootstrap has a fixed seed)
    assert cell_stats(manifest, rows, metrics)[0] == cell_stats(manifest, rows, metrics)[0]


def test_holm_matches_the_step_down_by_hand():
    from noisesel.study.sweep.tables import holm

    got = holm([0.01, 0.04, 0.03, 0.005, math.nan])
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 -> 0.02, 0.03, 0.06, 0.04 -> running max 0.02, 0.03, 0.06, 0.06
    assert np.allclose(got[:4], [0.03, 0.06, 0.06, 0.02]) and math.isnan(got[4])
    assert holm([0.5, 0.9]).tolist() == [1.0, 1.0]


def test_the_equivalence_test_tells_no_effect_from_an_effect_and_from_too_few_seeds():
    from scipy.stats import ttest_1samp

    from noisesel.study.sweep.tables import tost_ratio

    rng = np.random.default_rng(11)
    a = rng.uniform(0.01, 0.02, 32)
    same = a * np.exp(rng.normal(0.0, 0.01, 32))          # within ±1 %: equivalent at ±5 %
    worse = a * np.exp(rng.normal(0.15, 0.01, 32))        # +16 %: not equivalent
    assert tost_ratio(a, same) < 1e-6 and tost_ratio(a, worse) > 0.5
    noisy = a * np.exp(rng.normal(0.0, 0.2, 4))[np.arange(32) % 4]  # no effect, but spread far wider than ±5 %
    assert tost_ratio(a[:4], noisy[:4]) > 0.05
    d = np.log(same) - np.log(a)
    by_hand = max(ttest_1samp(d, -math.log(1.05), alternative="greater").pvalue,
                  ttest_1samp(d, math.log(1.05), alternative="less").pvalue)
    assert tost_ratio(a, same) == pytest.approx(by_hand, rel=1e-12)
    assert math.isnan(tost_ratio(np.zeros(5), np.ones(5)))   # a metric that is not positive gets no test


def test_comparisons_keep_the_runs_that_did_not_finish_and_correct_per_family():
    from scipy.stats import wilcoxon

    rng = np.random.default_rng(3)
    a = rng.uniform(1.0, 2.0, 16)
    b = a * 1.3
    manifest, records = _synthetic(a, b, status_b={3: "diverged", 9: "diverged"})
    rows, _, metrics = run_rows(manifest, records)
    comp = {s["metric"]: s for s in comparisons(manifest, rows, metrics)[0]}
    e = comp["e"]
    assert e["n"] == 14 and (e["a_not_ok"], e["b_not_ok"]) == (0, 2)
    assert e["ratio_ci95_low"] <= 1.3 <= e["ratio_ci95_high"] and e["ratio_ci95_high"] - e["ratio_ci95_low"] < 1e-9
    # the two diverged runs ranked worst: every one of the 16 pairs has a lower
    assert e["wilcoxon_p_worst_rank"] == pytest.approx(wilcoxon(-np.ones(16) * np.arange(1, 17)).pvalue, rel=1e-12)
    assert e["family"] == comp["c"]["family"] == "secondary" and math.isnan(comp["c"]["wilcoxon_p"])
    assert e["wilcoxon_p_holm"] == e["wilcoxon_p"]  # c (equal in every seed) is not a test, so e is alone
    # the endpoints are their own family: two of them, each corrected against the other only
    for k, (ra, rb) in enumerate(zip(a, b), start=1):
        for v, x in (("a", ra), ("b", rb)):
            records[f"{v}{k}"]["metrics"] = {"rms_all_network": x, "rms_all_worst": x * (1.1 if k % 3 else 0.8),
                                             "e": x} if records[f"{v}{k}"]["status"] == "ok" else {}
    rows, _, metrics = run_rows(manifest, records)
    comp = {s["metric"]: s for s in comparisons(manifest, rows, metrics)[0]}
    ends = [comp["rms_all_network"], comp["rms_all_worst"]]
    assert [c["family"] for c in ends] == ["endpoint", "endpoint"]
    from noisesel.study.sweep.tables import holm

    assert [c["wilcoxon_p_holm"] for c in ends] == holm([c["wilcoxon_p"] for c in ends]).tolist()
    assert ends[0]["wilcoxon_p_holm"] > ends[0]["wilcoxon_p"]


def test_a_missing_record_is_a_missing_row():
    manifest, records = _synthetic([1.0, 2.0], [1.5, 2.5])
    del records["b2"]
    rows, _, _ = run_rows(manifest, records)
    assert [r["status"] for r in rows] == ["ok", "ok", "ok", "missing"]


# ---------------------------------------------------------------- the CLI on the local cluster
@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "local"
    args = ["sweep", PAPER, "--seeds", "1-4", "--grid", "controller.kappa=4,8", *SHORT, "--workers", "2",
            "--out", out]
    res = _cli(*args)
    assert res.returncode == 0, res.stderr + res.stdout
    return out, args, res


@pytest.mark.slow
def test_a_local_sweep_writes_every_table_and_resumes(local_sweep):
    out, args, res = local_sweep
    assert "mean [95 % CI]" in res.stdout and "Wilcoxon p" in res.stdout
    rows = _model_columns(out / "runs.csv")
    assert len(rows) == 2 * 4 * 2 and {r["status"] for r in rows} == {"ok"}
    assert {r["grid:controller.kappa"] for r in rows} == {"4", "8"}
    manifest = json.loads((out / "sweep.json").read_text())
    keys = {r["key"] for r in manifest["runs"]}
    assert {p.stem for p in (out / "runs").glob("*.json")} == keys
    assert {p.stem for p in (out / "runs").glob("*.toml")} == keys
    plots = sorted(p.name for p in (out / "plots" / "controller.kappa").glob("*.png"))
    assert "rms_all_a2_j1.png" in plots and "selection_flips.png" in plots
    with open(out / "cells.csv", newline="") as f:
        cells = list(csv.DictReader(f))
    n_metrics = len(rows[0]) - 7  # key, grid:controller.kappa, seed, variant, status, error, engine
    assert len(cells) == 2 * 2 * (n_metrics + len(WALL_COLUMNS))  # cells x variants x metrics
    # a saved config reruns the same run
    before = _model_columns(out / "runs.csv")
    victim = sorted(keys)[0]
    (out / "runs" / f"{victim}.json").unlink()
    again = _cli(*args)
    assert again.returncode == 0, again.stderr
    assert f"resuming: {len(keys) - 1} of {len(keys)}" in again.stdout and "1 new run(s)" in again.stdout
    assert _model_columns(out / "runs.csv") == before


def _sweep_until_a_run_is_saved(out: Path) -> tuple[subprocess.Popen, list]:
    """A 16-run sweep into ``out`` in a child process, once its first run is saved (or it ended)."""
    args = ["sweep", PAPER, "--seeds", "1-4", "--grid", "controller.kappa=4,8", *SHORT, "--workers", "2",
            "--out", out]
    proc = subprocess.Popen([*NOISESEL, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ, COLUMNS="200"))
    deadline = time.monotonic() + 300
    while not list((out / "runs").glob("*.json")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.02)
    return proc, args


@pytest.mark.slow
def test_ctrl_c_loses_only_the_runs_in_flight(tmp_path, local_sweep):
    out = tmp_path / "interrupted"
    proc, args = _sweep_until_a_run_is_saved(out)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    saved = list((out / "runs").glob("*.json"))
    if proc.returncode == 0:
        pytest.skip("the sweep finished before the interrupt arrived")
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
    assert saved and all(json.loads(p.read_text())["status"] == "ok" for p in saved)
    assert not list((out / "runs").glob(".*partial*"))
    res = _cli(*args)
    assert res.returncode == 0 and "resuming" in res.stdout
    assert _model_columns(out / "runs.csv") == _model_columns(local_sweep[0] / "runs.csv")


@pytest.mark.slow
def test_sigterm_stops_the_workers_and_keeps_the_finished_runs(tmp_path, local_sweep):
    """SIGTERM (a scheduler's kill, a closed terminal) leaves what Ctrl-C leaves: the finished runs, no partial
    record, no worker process, exit 143, and a resumable folder."""
    import psutil

    out = tmp_path / "terminated"
    proc, args = _sweep_until_a_run_is_saved(out)
    children = psutil.Process(proc.pid).children(recursive=True) if proc.poll() is None else []
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the sweep finished before the signal arrived")
    assert proc.returncode == 143 and "terminated" in err and "Traceback" not in err, err
    _, alive = psutil.wait_procs(children, timeout=30)
    assert children and not alive, f"worker processes outlived the sweep: {alive}"
    saved = list((out / "runs").glob("*.json"))
    assert saved and all(json.loads(p.read_text())["status"] == "ok" for p in saved)
    assert not list((out / "runs").glob(".*partial*"))
    res = _cli(*args)
    assert res.returncode == 0 and "resuming" in res.stdout


@pytest.mark.slow
def test_an_unreachable_scheduler_is_a_clear_error(tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    res = _cli("sweep", PAPER, "--seeds", "1", "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout", "1",
               "--out", tmp_path / "s", timeout=120)
    assert res.returncode == 2 and "--scheduler" in res.stderr and "cannot reach" in res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "s").exists()


@pytest.mark.parametrize("reply", [b"", b"HTTP/1.1 200 OK\r\n\r\n" + b"\xff" * 64])
def test_a_server_that_is_not_a_dask_scheduler_is_a_clear_error_within_the_timeout(tmp_path, reply):
    """A server that says nothing (an HTTP server waiting for a request) or sends bytes that are no Dask
    handshake: exit 2 within --connect-timeout, not a hang or a MemoryError."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    port = srv.getsockname()[1]
    held = []

    def serve():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            held.append(conn)
            if reply:
                conn.sendall(reply)

    threading.Thread(target=serve, daemon=True).start()
    t0 = time.monotonic()
    try:
        res = _cli("sweep", PAPER, "--seeds", "1", "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout",
                   "2", "--out", tmp_path / "s", timeout=120)
    finally:
        srv.close()
        for c in held:
            c.close()
    assert res.returncode == 2 and "--scheduler" in res.stderr and "Dask" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr and time.monotonic() - t0 < 60


# ---------------------------------------------------------------- a tcp cluster
class _Cluster:
    """A ``dask scheduler`` and ``dask worker`` processes (no nannies: a killed worker stays dead) on 127.0.0.1."""

    def __init__(self, folder: Path, *extra: str):
        self.extra = [str(e) for e in extra]
        self.procs: list[subprocess.Popen] = []
        sched_file = folder / "scheduler.json"
        self._spawn("scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file", str(sched_file))
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        self.address = json.loads(sched_file.read_text())["address"]

    def _spawn(self, *args: str) -> subprocess.Popen:
        p = subprocess.Popen([sys.executable, "-m", "dask", *args, "--no-dashboard", *self.extra],
                             env=dict(os.environ, OMP_NUM_THREADS="1"), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        self.procs.append(p)
        return p

    def add_worker(self) -> subprocess.Popen:
        return self._spawn("worker", self.address, "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1")

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.fixture(scope="module")
def tcp_cluster(tmp_path_factory):
    """A scheduler and two workers on 127.0.0.1: ``(address, [scheduler, worker, worker])``."""
    cluster = _Cluster(tmp_path_factory.mktemp("cluster"))
    try:
        for _ in range(2):
            cluster.add_worker()
        from distributed import Client

        with Client(cluster.address, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
        yield cluster.address, cluster.procs
    finally:
        cluster.stop()


def _on(address: str, local_sweep, out: Path) -> list:
    """The local sweep's command, on the cluster at ``address``, into ``out``."""
    args = [out if a == local_sweep[0] else a for a in local_sweep[1]]
    i = args.index("--workers")
    return [*args[:i], *args[i + 2:], "--scheduler", address]


@pytest.mark.slow
def test_a_tcp_cluster_gives_the_local_tables(tcp_cluster, local_sweep, tmp_path):
    address, _ = tcp_cluster
    out = tmp_path / "tcp"
    res = _cli(*_on(address, local_sweep, out))
    assert res.returncode == 0, res.stderr + res.stdout
    assert _model_columns(out / "runs.csv") == _model_columns(local_sweep[0] / "runs.csv")
    for name in ("cells.csv", "comparisons.csv"):
        with open(out / name) as f, open(local_sweep[0] / name) as g:
            mine = [r for r in csv.DictReader(f) if r["metric"] not in WALL_COLUMNS]
            theirs = [r for r in csv.DictReader(g) if r["metric"] not in WALL_COLUMNS]
        assert mine == theirs, name


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_loses_nothing(tcp_cluster, local_sweep, tmp_path):
    address, procs = tcp_cluster
    out = tmp_path / "killed"
    proc = subprocess.Popen([*NOISESEL, *map(str, _on(address, local_sweep, out))], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, COLUMNS="200"))
    deadline = time.monotonic() + 300
    while len(list((out / "runs").glob("*.json"))) < 1 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    done_at_kill = len(list((out / "runs").glob("*.json")))
    victim = procs[1]
    victim.send_signal(signal.SIGKILL)
    victim.wait(timeout=30)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr + stdout
    assert done_at_kill < len(json.loads((out / "sweep.json").read_text())["runs"])
    assert len(list((out / "runs").glob("*.json"))) == len(set(r["key"] for r in json.loads(
        (out / "sweep.json").read_text())["runs"]))
    assert _model_columns(out / "runs.csv") == _model_columns(local_sweep[0] / "runs.csv")


# ---------------------------------------------------------------- TLS
def _certificates(d: Path) -> dict[str, Path]:
    """A CA and one certificate it signed (for the cluster and the client alike), made with openssl."""
    openssl = shutil.which("openssl")
    if openssl is None:
        pytest.skip("openssl is not installed")

    def run(*args):
        subprocess.run([openssl, *args], cwd=d, check=True, capture_output=True)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=test-ca",
        "-keyout", "ca.key", "-out", "ca.pem")
    run("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=party", "-keyout", "party.key", "-out", "party.csr")
    run("x509", "-req", "-in", "party.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-days", "2",
        "-out", "party.pem")
    return {"ca": d / "ca.pem", "cert": d / "party.pem", "key": d / "party.key"}


@pytest.mark.slow
def test_a_tls_cluster_takes_the_tls_options(tmp_path):
    c = _certificates(tmp_path)
    tls = ["--tls-ca-file", c["ca"], "--tls-cert", c["cert"], "--tls-key", c["key"]]
    cluster = _Cluster(tmp_path, "--protocol", "tls", *tls)
    try:
        address = cluster.address
        assert address.startswith("tls://")
        cluster.add_worker()
        common = ["sweep", PAPER, "--seeds", "1", "--variant", "with-selection", *SHORT]
        res = _cli(*common, "--scheduler", address, *tls, "--connect-timeout", "60", "--out", tmp_path / "s")
        assert res.returncode == 0, res.stderr + res.stdout
        assert [r["status"] for r in _model_columns(tmp_path / "s" / "runs.csv")] == ["ok"]
        # without the certificates the client does not even try
        res = _cli(*common, "--scheduler", address, "--out", tmp_path / "t")
        assert res.returncode == 2 and "needs --tls-ca-file" in res.stderr
        # plain tcp to a TLS scheduler is refused by it
        plain = address.replace("tls://", "tcp://")
        res = _cli(*common, "--scheduler", plain, "--connect-timeout", "2", "--out", tmp_path / "u")
        assert res.returncode == 2 and "--scheduler" in res.stderr and "Traceback" not in res.stderr
    finally:
        cluster.stop()


@pytest.mark.slow
def test_a_failed_record_is_run_again_but_a_divergence_is_kept(tmp_path):
    from noisesel.study.sweep.runs import RunStore

    store = RunStore(tmp_path)
    for key, status in (("a", "ok"), ("b", "diverged"), ("c", "failed")):
        store.save(key, {"status": status, "error": "", "metrics": {}})
    assert [store.done(k) for k in "abcd"] == [True, True, False, False]


def test_every_variant_of_a_cell_is_measured_on_the_same_honest_agents():
    """The network endpoint averages over the scenario's honest agents (no fault, true R never above the reference
    level), whatever the variant's policy: without selection there is no ξ, yet the same agents count."""
    import noisesel
    from noisesel.study.report import scenario_honest_agents
    from noisesel.study.sweep.tables import network_over

    paper = Path(__file__).resolve().parents[1] / "configs" / "paper.toml"
    plan = make_plan(paper, [1], variants=["with-selection", "without-selection"])
    assert {r.honest for r in plan.runs} == {(2, 4)}                       # agents 1 and 3 get noisy
    assert all(r["honest"] == [2, 4] for r in plan.manifest()["runs"])
    liar = noisesel.with_overrides(noisesel.load_config(paper), {"faults": [{"kind": "bias", "agent": 4, "t": 1.0}]})
    assert scenario_honest_agents(liar) == [2]
    row = {"status": "ok", "rms_all_network": 9.0, **{f"rms_all_a{a}_j{j}": float(a) for a in range(1, 5)
                                                       for j in range(1, 4)}}
    network_over(row, [2, 4])
    assert row["rms_all_network"] == pytest.approx(math.sqrt(10.0))
