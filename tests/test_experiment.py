"""Tests of vsa.experiment: the controllers it builds, the set it writes, the numbers recomputed from the files."""
import hashlib
import json
import os
import platform
import subprocess
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

import vsa
import vsa.experiment as experiment
import vsa.fast.compiled as compiled
from vsa.core.model import VSAModel
from vsa.core.nmpc import NMPC
from vsa.core.rti import RTI
from vsa.core.slmpc import SLMPC
from vsa.experiment import check_claims, claims_text, make_controller, provenance, run_experiment
from vsa.io import OptionError
from vsa.lab.emulation import RIG_ENCODERS
from vsa.lab.metrics import rmse_deg, timing_ms
from vsa.lab.reference import paper_reference
from vsa.lab.simulate import SimResult, simulate

MODEL = VSAModel()


class FakeCompiledSLMPC(SLMPC):
    backend = "compiled"


def _no_compiler(*a, **k):
    raise compiled.CompileError("no C compiler: no cc or gcc on PATH")


def test_auto_uses_the_compiled_classes_when_they_build(monkeypatch):
    monkeypatch.setattr(compiled, "CompiledSLMPC", FakeCompiledSLMPC)
    c = make_controller("slmpc", MODEL, horizon=10)
    assert type(c) is FakeCompiledSLMPC and c.horizon == 10 and c.fallback_reason == ""
    assert type(make_controller("slmpc", MODEL, backend="core")) is SLMPC
    assert type(make_controller("slmpc", MODEL, backend="numpy")) is SLMPC
    assert type(make_controller("nmpc", MODEL)) is NMPC               # no compiled variant: the core class


def test_auto_falls_back_to_the_core_class_with_the_reason(monkeypatch):
    monkeypatch.setattr(compiled, "CompiledSLMPC", _no_compiler)
    monkeypatch.setattr(compiled, "CompiledRTI", _no_compiler)
    for name, cls in (("slmpc", SLMPC), ("rti", RTI)):
        c = make_controller(name, MODEL)
        assert type(c) is cls and c.backend == cls.backend
        assert c.fallback_reason.endswith("no C compiler: no cc or gcc on PATH")
        assert cls.fallback_reason == ""                              # the class attribute untouched
        with pytest.raises(compiled.CompileError, match="no C compiler"):
            make_controller(name, MODEL, backend="compiled")


def test_an_option_only_the_core_class_has_is_a_fallback_a_bad_option_an_error():
    c = make_controller("slmpc", MODEL, blocks=5)            # CompiledSLMPC compiles the dense QP only
    assert type(c) is SLMPC and c.settings.blocks == (1, 2, 3, 5, 9) and "blocks" in c.fallback_reason
    with pytest.raises(ValueError, match="horizon"):
        make_controller("slmpc", MODEL, horizon=1)
    with pytest.raises(ValueError, match="controller"):
        make_controller("lqr", MODEL)
    with pytest.raises(ValueError, match="backend"):
        make_controller("slmpc", MODEL, backend="gpu")
    with pytest.raises(ValueError, match="no compiled variant"):
        make_controller("nmpc", MODEL, backend="compiled")


def test_provenance_names_the_versions_the_commit_and_the_machine():
    p = provenance()
    assert p["vsa"] == version("vsa-slmpc")
    assert p["versions"] == {k: version(k) for k in ("numpy", "scipy", "casadi", "daqp", "cvxpy", "sympy")}
    assert p["machine"]["cores"] == os.cpu_count() and p["machine"]["python"] == platform.python_version()
    root = Path(vsa.__file__).resolve().parents[1]
    if (root / ".git").exists():
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True).stdout
        assert p["git"]["commit"] == head.strip() and isinstance(p["git"]["dirty"], bool)
    p["versions"]["numpy"] = "changed"
    assert provenance()["versions"]["numpy"] == version("numpy")       # a fresh copy each call


def test_the_set_is_consistent_and_says_how_it_was_made(tmp_path, monkeypatch):
    monkeypatch.setattr(compiled, "CompiledSLMPC", _no_compiler)
    out = tmp_path / "res"
    doc = run_experiment(["slmpc", "rti"], out=out, duration=0.3, warmup=0)
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "results.json", "rti.npz", "slmpc.npz",
                                                     "table.md"]
    assert json.loads((out / "results.json").read_text()) == doc
    manifest = json.loads((out / "manifest.json").read_text())
    for name, entry in manifest["files"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == entry["sha256"]
    assert manifest["provenance"] == doc["provenance"]
    for name in ("slmpc", "rti"):
        res, s = SimResult.load(out / f"{name}.npz"), doc["controllers"][name]
        assert s["n"] == 31 == len(res.t)
        assert s["rmse_deg"] == pytest.approx(rmse_deg(res), rel=1e-12)
        assert s["time_ms"] == pytest.approx(timing_ms(res.compute_time), rel=1e-12) and "p99" in s["time_ms"]
        assert res.meta["provenance"]["versions"] == doc["provenance"]["versions"] and res.meta["mode"] == "ideal"
    ctl = doc["provenance"]["controllers"]
    assert ctl["slmpc"]["class"] == "SLMPC" and ctl["slmpc"]["backend"] == "numpy"
    assert "no C compiler" in ctl["slmpc"]["fallback_reason"] and ctl["slmpc"]["settings"]["horizon"] == 20
    assert ctl["rti"]["backend"] in ("compiled", "casadi-vm")
    assert "no C compiler" in (out / "table.md").read_text()
    # the numbers are those of a direct run of the same controller
    direct = simulate(SLMPC(MODEL), MODEL, paper_reference(duration=0.3))
    np.testing.assert_allclose(SimResult.load(out / "slmpc.npz").u, direct.u, rtol=0, atol=1e-9)


def test_an_earlier_sets_stale_members_go_foreign_files_stay(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    (out / "nmpc.npz").write_bytes(b"an earlier run's")
    (out / "notes.txt").write_text("the user's")
    run_experiment(["slmpc"], out=out, duration=0.1, warmup=0, backend="core")
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "notes.txt", "results.json", "slmpc.npz",
                                                     "table.md"]


def test_options_are_checked_before_any_work(tmp_path, monkeypatch):
    ran = []
    monkeypatch.setattr(experiment, "simulate", lambda *a, **k: ran.append(a))
    (tmp_path / "f").write_text("x")
    cases = [({"controllers": []}, "controllers"), ({"controllers": "slmpc"}, "controllers"),
             ({"controllers": ["lqr"]}, "controllers"), ({"controllers": ["slmpc", "slmpc"]}, "controllers"),
             ({"duration": 0.001}, "duration"), ({"duration": 1e12}, "duration"), ({"duration": "1"}, "duration"),
             ({"duration": True}, "duration"), ({"substeps": 0}, "substeps"), ({"substeps": 2.5}, "substeps"),
             ({"warmup": -1}, "warmup"), ({"out": tmp_path / "f"}, "out"), ({"figures": tmp_path / "f"}, "figures"),
             ({"out": ""}, "out"), ({"progress": "yes"}, "progress"), ({"rig": 1}, "rig"),
             ({"offset_free": True}, "offset_free"), ({"backend": "gpu"}, "backend"),
             ({"out": "/proc/vsa-results"}, "out")]
    for kw, name in cases:
        with pytest.raises(OptionError) as info:
            run_experiment(**{"controllers": ["slmpc"], "out": tmp_path / "res", "duration": 0.5, **kw})
        assert info.value.option == name and "\n" not in str(info.value), (kw, str(info.value))
    assert ran == [] and sorted(p.name for p in tmp_path.iterdir()) == ["f"]


def test_a_compile_error_of_backend_compiled_comes_before_any_run(tmp_path, monkeypatch):
    ran = []
    monkeypatch.setattr(experiment, "simulate", lambda *a, **k: ran.append(a))
    monkeypatch.setattr(compiled, "CompiledRTI", _no_compiler)
    with pytest.raises(compiled.CompileError):
        run_experiment(["slmpc", "rti"], out=tmp_path / "res", duration=0.1, backend="compiled")
    assert ran == [] and list(tmp_path.iterdir()) == []                 # the new folder removed again


def test_rig_setup_uses_the_paper_delays_and_the_rig_encoders():
    for name in experiment.CONTROLLERS:
        paper = experiment.PAPER_VALUES["nmpc" if name == "rti" else name]["time_ms_mean"]
        for offset_free in (False, True):
            kw = experiment.rig_setup(name, MODEL, 0.01, offset_free)
            assert kw["emulation"].delay == pytest.approx(1e-3 * paper) and kw["delay_compensation"] is True
            assert kw["emulation"].counts_per_rev == RIG_ENCODERS == kw["estimator"].settings.counts_per_rev
            assert kw["estimator"].Ts == 0.01 and kw["estimator"].disturbance_kind == ("input" if offset_free else None)


def test_the_offset_free_rig_run_estimates_the_disturbance(tmp_path):
    doc = run_experiment(["slmpc"], out=tmp_path / "res", duration=0.3, warmup=0, rig=True, offset_free=True,
                         backend="core")
    res = SimResult.load(tmp_path / "res" / "slmpc.npz")
    assert doc["mode"]["name"] == "rig+offset-free" == res.meta["mode"]
    assert doc["mode"]["delays_s"] == {"slmpc": 1.25e-3}
    assert res.meta["estimator"]["disturbance"] == "input" and res.meta["emulation"]["counts_per_rev"] == RIG_ENCODERS
    assert res.disturbance_est.shape == (len(res.t), 1) and np.all(np.isfinite(res.disturbance_est))
    assert doc["provenance"]["seeds"] == {"emulation": 0}
    rms = np.sqrt(np.mean((res.x_est - res.x) ** 2, axis=0))
    assert doc["controllers"]["slmpc"]["estimate_rms"]["psi1"] == pytest.approx(rms[0], rel=1e-12)
    # the readings are whole counts of the true angles (floor: at most one count below)
    q = 2 * np.pi / RIG_ENCODERS["psi1"]
    lag = res.x[:, 0] - res.y_meas[:, 0]
    assert np.all((lag >= -1e-12) & (lag < q + 1e-12))
    assert "offset-free" in (tmp_path / "res" / "table.md").read_text()


def test_claims_are_stated_beside_the_papers_words_without_invented_criteria():
    base = {"rmse_deg": 1.0, "time_ms": {"mean": 1.0}, "violation": {"I1": 0.0, "I2": 0.0, "Iw": 0.0, "d": 0.1},
            "total_variation": {"I1": 1.0, "I2": 1.0, "Iw": 1.0}}
    s = dict(base, rmse_deg=0.9, time_ms={"mean": 0.4}, total_variation={"I1": 2.0, "I2": 0.5, "Iw": 0.5})
    c = check_claims({"slmpc": s, "nmpc": base})
    assert c["a_rmse"]["better"] == "slmpc" and c["a_rmse"]["slmpc_over_nmpc"] == pytest.approx(0.9)
    assert c["b_time"]["slmpc_over"]["nmpc"] == pytest.approx(0.4)
    assert c["d_smoother"]["slmpc_over_nmpc"] == {"I1": 2.0, "I2": 0.5, "Iw": 0.5}
    assert c["c_bounds"]["nmpc"] == {"inputs_inside": True, "largest_state_violation": {"d": 0.1}}
    text = "\n".join(claims_text(c))
    assert "the reverse of the paper" in text and "SLMPC/NMPC = 0.40" in text
    assert "I1 2.00 (rougher)" in text and "I2 0.50 (smoother)" in text
    assert "here too NMPC tracks better" in "\n".join(claims_text(check_claims({"slmpc": dict(s, rmse_deg=3.0),
                                                                               "nmpc": base})))


@pytest.mark.slow
def test_the_figures_are_byte_reproducible(tmp_path):
    res = {"slmpc": simulate(SLMPC(MODEL), MODEL, paper_reference(duration=0.2))}
    a = experiment.write_figures(res, MODEL, tmp_path / "a")
    b = experiment.write_figures(res, MODEL, tmp_path / "b")
    assert [p.name for p in a] == [f"{n}.{e}" for n in experiment.FIGURE_NAMES for e in ("png", "pdf")]
    assert all(p.read_bytes() == q.read_bytes() for p, q in zip(a, b))
