"""Tests of vsa.sweep: rows equal direct runs, the cache keyed by what changes a number, files checked in one line."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import vsa.sweep as sweep
from vsa.core.model import VSAModel
from vsa.core.params import VSAParams
from vsa.core.slmpc import SLMPC
from vsa.fast.structured import StructuredSLMPC
from vsa.lab.emulation import RIG_ENCODERS, Emulation
from vsa.lab.estimation import EKF
from vsa.lab.metrics import rmse_deg
from vsa.lab.reference import paper_reference
from vsa.lab.simulate import simulate

SHORT = {"duration": 0.3, "backend": "core"}
ENV = dict(os.environ, MPLBACKEND="Agg", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sweep.yaml"


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("VSA_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("VSA_NO_CACHE", raising=False)
    return tmp_path / "cache" / "sweep"


@pytest.fixture
def counted(monkeypatch):
    calls = []
    real = sweep.run_config
    monkeypatch.setattr(sweep, "run_config", lambda c: calls.append(c) or real(c))
    return calls


def test_run_config_equals_a_direct_run_and_says_how_it_was_made():
    row = sweep.run_config({**SHORT, "perturb_seed": 7})
    plant = VSAModel(VSAParams().perturbed(np.random.default_rng(7), 0.2))
    res = simulate(SLMPC(VSAModel()), plant, paper_reference(duration=0.3), warmup=3)
    assert not row["failed"] and row["horizon"] == 20 and row["rmse_deg"] == pytest.approx(rmse_deg(res), rel=1e-12)
    assert row["controller_class"] == "SLMPC" and row["backend_used"] == "numpy" and row["fallback_reason"] == ""
    assert json.loads(row["settings"])["R"] == [1e-3, 1e-3, 1e-1]
    assert row["vsa_version"] and row["version_numpy"] == np.__version__ and row["machine"].endswith("cores")


def test_run_config_with_the_estimator_equals_a_direct_run():
    cfg = {**SHORT, "Ts": 0.02, "emulation": {"counts_per_rev": "rig", "delay": 1.25e-3},
           "estimator": {"disturbance": "input"}}
    row = sweep.run_config(cfg)
    assert not row["failed"], row["error"]
    m = VSAModel()
    res = simulate(SLMPC(m, Ts=0.02, horizon=10), m, paper_reference(Ts=0.02, duration=0.3), warmup=3, substeps=4,
                   emulation=Emulation(counts_per_rev=RIG_ENCODERS, delay=1.25e-3),
                   estimator=EKF(m, 0.02, disturbance="input", counts_per_rev=RIG_ENCODERS, noise_std=(0.0,) * 4),
                   delay_compensation=True)
    assert row["rmse_deg"] == pytest.approx(rmse_deg(res), rel=1e-12)
    rms = np.sqrt(np.mean((res.x_est - res.x) ** 2, axis=0))
    assert row["est_rms_dtheta1"] == pytest.approx(rms[m.state_index("dtheta1")], rel=1e-12)
    off = sweep.run_config({**cfg, "estimator": {"disturbance": "input", "delay_compensation": False}})
    assert off["rmse_deg"] != row["rmse_deg"] and "est_rms_dtheta1" not in sweep.run_config({**cfg, "estimator": None})


def test_the_formulations_map_to_their_controllers():
    cfg = {"duration": 0.3, "horizon": 30, "backend": "core"}
    m, ref = VSAModel(), paper_reference(duration=0.3)
    for form, ctrl in (("blocked", SLMPC(m, horizon=30, blocks=10)), ("structured", StructuredSLMPC(m, horizon=30))):
        row = sweep.run_config({**cfg, "formulation": form})
        assert not row["failed"] and row["controller_class"] == type(ctrl).__name__, row["error"]
        assert row["rmse_deg"] == pytest.approx(rmse_deg(simulate(ctrl, m, ref, warmup=3)), rel=1e-9)
    assert json.loads(sweep.run_config({**cfg, "formulation": "blocked"})["settings"])["blocks"] == \
        list(SLMPC(m, horizon=30, blocks=10).settings.blocks)
    with pytest.raises(sweep.SweepFileError, match="formulation"):
        sweep.normalize_config({"controller": "rti", "formulation": "blocked"})


def test_the_cache_resumes_and_marks_cached_rows(cache_dir, counted):
    configs = sweep.grid(SHORT, Ts=[0.01, 0.02])
    first = sweep.run_sweep(configs[:1], n_jobs=1)
    df = sweep.run_sweep(configs, n_jobs=1)                      # resumes: one new run
    assert len(counted) == 2 and list(df["cached"]) == [True, False] and not first["cached"].any()
    assert df["rmse_deg"].iloc[0] == first["rmse_deg"].iloc[0]
    again = sweep.run_sweep(configs, n_jobs=1)
    assert len(counted) == 2 and again["cached"].all() and again.attrs["notes"] == []
    # the same configuration twice is run once
    sweep.run_sweep([{**SHORT, "Ts": 0.005}] * 2, cache=False, n_jobs=1)
    assert len(counted) == 3


def test_the_cache_key_covers_backend_code_and_versions(monkeypatch):
    k = sweep.config_key
    base = k(SHORT)
    assert k({**SHORT, "backend": "auto"}) != base
    monkeypatch.setattr(sweep, "code_fingerprint", lambda: "another code")
    assert k(SHORT) != base
    monkeypatch.undo()
    real = sweep.provenance
    monkeypatch.setattr(sweep, "provenance", lambda: {**real(), "versions": {**real()["versions"], "numpy": "0"}})
    assert k(SHORT) != base


def test_equivalent_configurations_share_a_key():
    k = sweep.config_key
    assert k({}) == k({"horizon": None}) == k({"horizon": 20}) == k({"horizon": None, "horizon_time": 0.2})
    assert k({"Ts": 0.01}) == k({"Ts": 1e-2}) and k({"duration": 16}) == k({"duration": 16.0})
    assert k({"perturb_rel": 0.1}) == k({}) != k({"perturb_seed": 1}) != k({"perturb_seed": 1, "perturb_rel": 0.1})
    assert k({"emulation": {"counts_per_rev": "rig"}}) == k({"emulation": {"counts_per_rev": dict(RIG_ENCODERS)}})
    assert k({"estimator": {}}) == k({"estimator": {"delay_compensation": True}}) != k({})
    cfg = sweep.normalize_config({"horizon": 20, "Q": [100, 0.1]})
    assert cfg == sweep.normalize_config(cfg) and cfg["Q"] == [100.0, 0.1]           # idempotent


@pytest.mark.parametrize("damage", [b"", b"{", b"garbage\x00\xff", b'{"rmse_deg": 99.0}'])
def test_a_damaged_cache_entry_is_recomputed(cache_dir, counted, damage):
    first = sweep.run_sweep([SHORT], n_jobs=1)
    entry = next(p for p in cache_dir.iterdir() if not p.name.endswith(".json"))
    entry.write_bytes(damage)
    df = sweep.run_sweep([SHORT], n_jobs=1)
    assert len(counted) == 2 and not df["cached"].any() and df["rmse_deg"].iloc[0] == first["rmse_deg"].iloc[0]


def test_an_unusable_cache_is_a_note_and_the_sweep_runs(tmp_path, monkeypatch):
    (tmp_path / "file").write_text("x")
    monkeypatch.setenv("VSA_CACHE_DIR", str(tmp_path / "file"))
    df = sweep.run_sweep([SHORT], n_jobs=1)
    assert not df["failed"].any() and len(df.attrs["notes"]) == 1 and "not used" in df.attrs["notes"][0]


def test_VSA_NO_CACHE_is_parsed_strictly(cache_dir, counted, monkeypatch):
    for value, runs in (("1", 2), ("yes", 4), ("false", 5), ("0", 5), ("", 5)):   # calls of run_config so far
        monkeypatch.setenv("VSA_NO_CACHE", value)
        sweep.run_sweep([SHORT], n_jobs=1)
        sweep.run_sweep([SHORT], n_jobs=1)
        assert len(counted) == runs, value
    monkeypatch.setenv("VSA_NO_CACHE", "banana")
    with pytest.raises(ValueError, match="VSA_NO_CACHE='banana'"):
        sweep.run_sweep([SHORT], n_jobs=1)


def test_n_jobs_is_capped_at_the_runs_and_the_cores():
    cores = os.cpu_count()
    assert sweep.workers(24, 4) == min(4, cores) and sweep.workers(-1, 100) == cores
    assert sweep.workers(-1, 1) == 1 and sweep.workers(2, 0) == 1
    with pytest.raises(ValueError, match="n_jobs"):
        sweep.run_sweep([SHORT], n_jobs=0)


#: (file name, content, the key the one-line message must name)
BAD_FILES = [
    ("unknown_top.yaml", "base: {duration: 0.5}\ngrids: {Ts: [0.01]}\n", "grids"),
    ("unknown_base.yaml", "base: {Tss: 0.01}\n", "base.Tss"),
    ("unknown_mc.yaml", "base: {}\nmonte_carlo: {n: 2, sead: 1}\n", "monte_carlo"),
    ("unknown_emulation.yaml", "base: {emulation: {noise: 0.1}}\n", "base.emulation"),
    ("unknown_grid.yaml", "base: {}\ngrid: {Tss: [0.01]}\n", "grid"),
    ("horizon0.yaml", "base: {horizon: 0}\n", "base.horizon"),
    ("horizon79.yaml", "base: {horizon: 7.9}\n", "base.horizon"),
    ("horizontrue.yaml", "base: {horizon: true}\n", "base.horizon"),
    ("substeps0.yaml", "base: {substeps_per_10ms: 0}\n", "base.substeps_per_10ms"),
    ("ts_string.yaml", "base: {Ts: 1e-2}\n", "base.Ts"),
    ("ts_negative.json", '{"base": {"Ts": -0.01}}', "base.Ts"),
    ("controller.yaml", "base: {controller: lqr}\n", "base.controller"),
    ("backend.yaml", "base: {backend: gpu}\n", "base.backend"),
    ("nmpc_compiled.yaml", "base: {controller: nmpc, backend: compiled}\n", "base.backend"),
    ("q_len.yaml", "base: {Q: [1.0]}\n", "base.Q"),
    ("r_zero.yaml", "base: {R: [0.001, 0, 0.1]}\n", "base.R"),
    ("perturb_rel.yaml", "base: {perturb_rel: 1.5}\n", "base.perturb_rel"),
    ("grid_scalar.yaml", "base: {}\ngrid: {Ts: 0.01}\n", "grid.Ts"),
    ("grid_empty.yaml", "base: {}\ngrid: {Ts: []}\n", "grid.Ts"),
    ("grid_bad_value.yaml", "base: {}\ngrid: {horizon: [10, 0]}\n", "grid.horizon"),
    ("mc_n0.yaml", "base: {}\nmonte_carlo: {n: 0}\n", "monte_carlo.n"),
    ("mc_true.yaml", "base: {}\nmonte_carlo: true\n", "monte_carlo"),
    ("base_list.yaml", "base: [1]\n", "base"),
    ("n_jobs0.yaml", "base: {}\nn_jobs: 0\n", "n_jobs"),
    ("cache.yaml", "base: {}\ncache: maybe\n", "cache"),
    ("out_empty.yaml", "base: {}\nout: ''\n", "out"),
    ("horizon_time.yaml", "base: {horizon_time: 0.001}\n", "base.horizon_time"),
    ("grid_horizon_time.yaml", "base: {}\ngrid: {horizon_time: [0.2, 0.001]}\n", "grid.horizon_time"),
    ("duration.yaml", "base: {duration: 0.001}\n", "base.duration"),
    ("empty.yaml", "", "mapping"), ("comments.yaml", "# nothing\n", "mapping"), ("null.json", "null", "mapping"),
    ("list.json", "[1, 2]", "mapping"), ("bad.json", '{"base": {', "not valid JSON"),
    ("bad.yaml", "base: {duration: [0.5\n", "not valid YAML"), ("tabs.yaml", "base:\n\t- x\n", "not valid YAML"),
    ("sweep.toml", "[base]\n", "file type"), ("missing.yaml", None, "cannot be read"),
    ("big.yaml", "base: {}\ngrid: {horizon: [" + ", ".join(map(str, range(2, 202))) + "], Ts: ["
     + ", ".join(f"{0.001 * (i + 1):.3f}" for i in range(60)) + "]}\n", "max_runs"),
    ("est_unknown.yaml", "base: {estimator: {disturbnce: input}}\n", "base.estimator"),
    ("est_kind.yaml", "base: {estimator: {disturbance: torque}}\n", "base.estimator"),
    ("est_counts.yaml", "base: {estimator: {counts_per_rev: {psi1: 8000}}}\n", "base.estimator"),
    ("est_bool.yaml", "base: {estimator: {delay_compensation: maybe}}\n", "base.estimator"),
    ("est_std.yaml", "base: {estimator: {disturbance: input, disturbance_std: -1}}\n", "base.estimator"),
    ("est_matrix.yaml", "base: {estimator: {disturbance: input, disturbance_matrix: [1, 2]}}\n", "base.estimator"),
    ("est_grid.yaml", "base: {}\ngrid: {estimator: [null, {disturbance: torque}]}\n", "grid.estimator"),
]


@pytest.mark.parametrize("name, text, key", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_a_bad_sweep_file_is_one_line_naming_the_file_and_the_key(tmp_path, name, text, key):
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    with pytest.raises(sweep.SweepFileError) as info:
        sweep.load_sweep_file(path)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{path}: ") and key in msg, msg


def test_max_runs_allows_a_big_sweep_explicitly(tmp_path):
    (tmp_path / "a.yaml").write_text("base: {}\nmax_runs: 20000\nmonte_carlo: {n: 12000}\n")
    configs, opts = sweep.load_sweep_file(tmp_path / "a.yaml")
    assert len(configs) == 12000 and opts == {"max_runs": 20000}
    (tmp_path / "b.yaml").write_text("base: {}\nmonte_carlo: {n: 12000}\n")
    assert len(sweep.load_sweep_file(tmp_path / "b.yaml", max_runs=12000)[0]) == 12000
    with pytest.raises(sweep.SweepFileError, match="max_runs = 100"):
        sweep.load_sweep_file(tmp_path / "b.yaml", max_runs=100)


def test_grid_and_monte_carlo():
    assert [c["Ts"] for c in sweep.grid({"horizon": 10}, Ts=[0.01, 0.02])] == [0.01, 0.02]
    for bad in ({"Ts": 0.01}, {"controller": "slmpc"}, {"Ts": []}):
        with pytest.raises(ValueError, match="non-empty list"):
            sweep.grid({}, **bad)
    a = sweep.monte_carlo({"emulation": {"delay": 0.001}}, 5, seed=2)
    assert a == sweep.monte_carlo({"emulation": {"delay": 0.001}}, 5, seed=2) != sweep.monte_carlo({}, 5, seed=3)
    assert len({c["perturb_seed"] for c in a}) == 5 and all(c["emulation"]["seed"] == c["perturb_seed"] for c in a)
    for bad in (0, -3, True, 2.5):
        with pytest.raises(ValueError, match="n"):
            sweep.monte_carlo({}, bad)


def test_the_example_sweep_file_runs(tmp_path):
    env = dict(ENV, VSA_CACHE_DIR=str(tmp_path / "cache"))
    out = tmp_path / "example.csv"
    proc = subprocess.run([sys.executable, "-m", "vsa", "sweep", str(EXAMPLE), "--out", str(out), "--n-jobs", "1"],
                          capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    import pandas as pd

    df = pd.read_csv(out)
    configs, _ = sweep.load_sweep_file(EXAMPLE)
    assert len(df) == len(configs) == 4 and not df["failed"].any() and not df["cached"].any()
    assert sorted(set(df["controller"])) == ["rti", "slmpc"] and df["perturb_seed"].nunique() == 2
    proc = subprocess.run(proc.args, capture_output=True, text=True, env=env)
    assert proc.returncode == 0 and "4 runs (4 from the cache)" in proc.stdout, proc.stdout + proc.stderr


@pytest.mark.slow
def test_parallel_processes_and_dask_equal_one_process():
    pytest.importorskip("dask.distributed")
    from dask.distributed import LocalCluster

    configs = sweep.grid(SHORT, Ts=[0.01, 0.02])
    one = sweep.run_sweep(configs, cache=False, n_jobs=1)
    local = sweep.run_sweep(configs, cache=False, n_jobs=2)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = sweep.run_sweep(configs, cache=False, scheduler=cluster.scheduler_address)
    np.testing.assert_array_equal(local["rmse_deg"], one["rmse_deg"])
    np.testing.assert_array_equal(remote["rmse_deg"], one["rmse_deg"])


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_killed_sweep_leaves_no_workers(tmp_path, sig):
    psutil = pytest.importorskip("psutil")
    (tmp_path / "s.yaml").write_text("base: {duration: 16.0, backend: core}\ngrid: {Ts: [0.01, 0.02, 0.005]}\n"
                                     "cache: false\nn_jobs: 2\n")
    proc = subprocess.Popen([sys.executable, "-m", "vsa", "sweep", "s.yaml"], cwd=tmp_path, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    end, kids = time.time() + 120, []
    while time.time() < end and proc.poll() is None and len(kids) < 2:
        kids = [k for k in psutil.Process(proc.pid).children(recursive=True) if "python" in k.name().lower()]
        time.sleep(0.1)
    time.sleep(2.0)                                  # the workers are running closed loops
    kids = psutil.Process(proc.pid).children(recursive=True)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode in (128 + sig, 130), err
    assert not psutil.wait_procs(kids, timeout=15)[1], "workers left running"
    assert "Traceback" not in err and not (tmp_path / "sweep.csv").exists()
