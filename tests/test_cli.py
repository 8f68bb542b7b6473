"""Tests of the command line ``vsa``: exit codes, one-line messages naming the option, outputs that respect the folder.

Exit 2 with one line on bad usage (before any work), 1 with one line on a failed run (a traceback
only with ``--debug``), 128 + n when stopped by a signal; a reader never sees a mix of two runs.
"""
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from importlib.metadata import version

import pytest

import vsa.experiment as experiment
from vsa.cli import main
from vsa.lab.simulate import SimResult
from vsa.runmode import fast_mode

ENV = dict(os.environ, MPLBACKEND="Agg", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
FAST = ["--controllers", "slmpc", "--duration", "0.2", "--backend", "core"]


def _snapshot(folder):
    return {p.relative_to(folder).as_posix(): (p.read_bytes() if p.is_file() else None)
            for p in sorted(folder.rglob("*"))}


def _run(argv, capsys):
    try:
        rc = main(argv)
    except SystemExit as exc:          # argparse's own exits
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """A working folder with a file, and an earlier result set in ``results/``."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file.txt").write_text("not a folder")
    res = tmp_path / "results"
    res.mkdir()
    (res / "slmpc.npz").write_bytes(b"earlier run")
    (res / "results.json").write_text("{}")
    return tmp_path


@pytest.fixture
def no_figures(monkeypatch):
    """Figures as one small file each (the plotting is not what these tests are about)."""
    def write(results, model, out_dir, Ts=0.01):
        for name in experiment.FIGURE_NAMES:
            (out_dir / f"{name}.png").write_text(f"{name} of {sorted(results)}")
    monkeypatch.setattr(experiment, "write_figures", write)


def test_version(capsys):
    rc, out, _ = _run(["--version"], capsys)
    assert rc == 0 and out.strip() == f"vsa {version('vsa-slmpc')}"
    proc = subprocess.run([sys.executable, "-m", "vsa", "--version"], capture_output=True, text=True, env=ENV)
    assert proc.returncode == 0 and proc.stdout.strip() == f"vsa {version('vsa-slmpc')}"


def test_help_shows_each_options_default(capsys):
    for command, n, defaults in (("reproduce", 8, ["all", "results", "None", "16.0", "2", "auto", "False"]),
                                 ("sweep", 4, ["the file's out, else sweep.csv", "the file's max_runs, else 10000"])):
        rc, out, _ = _run([command, "--help"], capsys)
        text = " ".join(out.split())                  # every option but --help and --debug shows its default
        assert rc == 0 and all(f"(default: {d})" in text for d in defaults) and text.count("(default:") == n, text


BAD_REPRODUCE = [
    (["--controllers", ","], "--controllers"), (["--controllers", ""], "--controllers"),
    (["--controllers", "slmpc,,rti"], "--controllers"), (["--controllers", "lqr"], "--controllers"),
    (["--controllers", "slmpc,slmpc"], "--controllers"), (["--duration", "0.001"], "--duration"),
    (["--duration", "1e12"], "--duration"), (["--duration", "-1"], "--duration"), (["--duration", "0"], "--duration"),
    (["--duration", "nan"], "--duration"), (["--duration", "inf"], "--duration"), (["--duration", "abc"], "--duration"),
    (["--substeps", "0"], "--substeps"), (["--substeps", "1.5"], "--substeps"), (["--backend", "gpu"], "--backend"),
    (["--out", "file.txt"], "--out"), (["--out", "file.txt/sub"], "--out"), (["--out", "."], "--out"),
    (["--out", "/proc/vsa-results"], "--out"), (["--figures", "file.txt"], "--figures"),
    (["--figures", "results/results.json"], "--figures"), (["--figures", "/proc/vsa-figures"], "--figures"),
    (["--offset-free"], "--offset-free"), (["--rig", "--offset-free", "--duration", "0"], "--duration"),
]


@pytest.mark.parametrize("args, option", BAD_REPRODUCE, ids=[" ".join(a) or "empty" for a, _ in BAD_REPRODUCE])
def test_bad_reproduce_usage_exits_2_with_one_line_and_writes_nothing(workdir, capsys, monkeypatch, args, option):
    ran = []
    monkeypatch.setattr(experiment, "simulate", lambda *a, **k: ran.append(a))
    before = _snapshot(workdir)
    rc, out, err = _run(["reproduce", *FAST, *args], capsys)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert option in err and "Traceback" not in err and out == ""
    assert ran == [] and _snapshot(workdir) == before


def test_out_dotdot_of_the_current_folder_is_the_current_folder(workdir, capsys):
    (workdir / "sub").mkdir()
    for out in (f"../{workdir.name}", "sub/..", str(workdir)):
        rc, _, err = _run(["reproduce", *FAST, "--out", out], capsys)
        assert rc == 2 and "the current folder" in err and len(err.strip().splitlines()) == 1, err


def test_a_symlink_loop_in_out_is_a_usage_error(workdir, capsys):
    os.symlink("loop", workdir / "loop")
    rc, _, err = _run(["reproduce", *FAST, "--out", "loop/res"], capsys)
    assert rc == 2 and "--out" in err and "RuntimeError" not in err and len(err.strip().splitlines()) == 1, err


def test_environment_switches_are_parsed_strictly(workdir, capsys, monkeypatch):
    for name in ("VSA_FAST", "VSA_NO_CACHE"):
        monkeypatch.setenv(name, "banana")
        rc, _, err = _run(["reproduce", *FAST], capsys)
        assert rc == 2 and name in err and "banana" in err and len(err.strip().splitlines()) == 1, err
        monkeypatch.setenv(name, "false")
    assert fast_mode() is False
    monkeypatch.setenv("VSA_FAST", "1")
    assert fast_mode() is True
    monkeypatch.setenv("VSA_FAST", "banana")
    with pytest.raises(ValueError, match="VSA_FAST='banana'"):
        fast_mode()


def test_VSA_BACKEND_of_earlier_versions_is_not_silently_ignored(workdir, capsys, monkeypatch, no_figures):
    monkeypatch.setenv("VSA_BACKEND", "foo")
    monkeypatch.setattr("vsa.cli.run_experiment", lambda **kw: (_ for _ in ()).throw(RuntimeError("stop")))
    rc, _, err = _run(["reproduce", *FAST], capsys)
    assert "VSA_BACKEND is not read any more; choose with --backend" in err and rc == 1


def test_a_failed_run_exits_1_with_one_line_and_a_traceback_only_with_debug(workdir, capsys, monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("the plant\nexploded")

    monkeypatch.setattr(experiment, "simulate", boom)
    before = _snapshot(workdir)
    rc, _, err = _run(["reproduce", *FAST], capsys)
    lines = err.strip().splitlines()
    assert rc == 1 and len(lines) == 1 and "RuntimeError: the plant exploded" in lines[0] and "--debug" in lines[0]
    assert _snapshot(workdir) == before                  # the earlier set intact, no staging folder left
    for argv in (["reproduce", *FAST, "--debug"], ["--debug", "reproduce", *FAST]):
        rc, _, err = _run(argv, capsys)
        assert rc == 1 and "Traceback" in err and "the plant" in err
    assert _snapshot(workdir) == before


def test_usage_errors_of_the_main_parser_are_one_line(capsys):
    for argv in ([], ["frob"], ["reproduce", "--nope"]):
        rc, _, err = _run(argv, capsys)
        assert rc == 2 and len(err.strip().splitlines()) == 1 and "error" in err


def test_reproduce_writes_its_files_only_and_keeps_the_folder(workdir, capsys, no_figures):
    out = workdir / "results"
    (out / "notes.txt").write_text("the user's")
    os.chmod(out, 0o2750)
    ino = out.stat().st_ino
    keeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], cwd=out)   # a program in DIR
    try:
        rc, out_text, err = _run(["reproduce", *FAST, "--figures", "results/figs"], capsys)
        assert rc == 0, err
        assert os.readlink(f"/proc/{keeper.pid}/cwd") == str(out)           # its folder still exists
    finally:
        keeper.kill()
    assert out.stat().st_ino == ino and (out.stat().st_mode & 0o7777) == 0o2750
    assert (out / "notes.txt").read_text() == "the user's"
    names = sorted(p.name for p in out.iterdir())
    assert names == ["figs", "manifest.json", "notes.txt", "results.json", "slmpc.npz", "table.md"]
    assert "backend numpy" in out_text


def test_reproduce_into_a_mount_point(tmp_path, capsys, no_figures, monkeypatch):
    """The results and the figures on mount points (a container volume, tmpfs, NFS): written into, not replaced."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")
    try:
        monkeypatch.chdir(tmp_path)
        for out in ("results", "mnt"):                 # only the figures on the mount, then both
            rc, _, err = _run(["reproduce", *FAST, "--out", out, "--figures", "mnt"], capsys)
            assert rc == 0, err
            assert os.path.ismount(mnt) and (mnt / "fig3.png").exists() and _consistent(tmp_path / out)
            assert json.loads((tmp_path / out / "manifest.json").read_text())["files"].keys() >= {
                os.path.relpath(mnt / "fig3.png", tmp_path / out)}
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


# --- sweeps ------------------------------------------------------------------------------------------


@pytest.fixture
def sweep_file(workdir, monkeypatch):
    import vsa.sweep as sweep

    ran = []
    monkeypatch.setattr(sweep, "run_config", lambda c: ran.append(c) or {**c, "failed": False, "rmse_deg": 1.25})
    monkeypatch.setenv("VSA_NO_CACHE", "1")
    (workdir / "c.yaml").write_text("base: {duration: 0.2}\nn_jobs: 1\n")
    return ran


@pytest.mark.parametrize("argv, name", [(["--out", "c.yaml"], "sweep file itself"),
                                        (["--out", "./x/../c.yaml"], "sweep file itself"),
                                        (["--out", "results"], "is a folder"),
                                        (["--out", "/proc/vsa.csv"], "cannot write"),
                                        (["--n-jobs", "0"], "--n-jobs"), (["--max-runs", "0"], "--max-runs")])
def test_a_sweep_cannot_overwrite_its_config_and_checks_its_output_first(workdir, capsys, sweep_file, argv, name):
    before = _snapshot(workdir)
    rc, _, err = _run(["sweep", "c.yaml", *argv], capsys)
    assert rc == 2 and name in err and len(err.strip().splitlines()) == 1, err
    assert sweep_file == [] and _snapshot(workdir) == before


def test_out_in_the_sweep_file_naming_the_file_is_refused(workdir, capsys, sweep_file):
    (workdir / "d.yaml").write_text("base: {duration: 0.2}\nout: d.yaml\n")
    os.symlink("d.yaml", workdir / "e.yaml")
    for name in ("d.yaml", "e.yaml"):
        rc, _, err = _run(["sweep", name], capsys)
        assert rc == 2 and f"{name}: out" in err and "sweep file itself" in err, err
    assert (workdir / "d.yaml").read_text().startswith("base:") and sweep_file == []
    rc, out, err = _run(["sweep", "c.yaml", "--out", "s.csv"], capsys)
    assert rc == 0 and "1 runs (0 from the cache), 0 failed" in out and "1.25" in (workdir / "s.csv").read_text()


def test_a_bad_sweep_file_is_one_line_naming_the_file_and_the_key(workdir, capsys, sweep_file):
    (workdir / "g.yaml").write_text("base: {duration: 0.2, horizon: 1}\n")
    rc, _, err = _run(["sweep", "g.yaml"], capsys)
    assert rc == 2 and "g.yaml: base.horizon" in err and len(err.strip().splitlines()) == 1


# --- killed at any moment: never a mix of two runs ------------------------------------------------------

CMD = [sys.executable, "-m", "vsa", "reproduce", "--controllers", "slmpc", "--duration", "0.5", "--backend", "core"]


def _consistent(out):
    """A complete set: the manifest's hashes match, results.json names exactly the .npz files."""
    manifest = json.loads((out / "manifest.json").read_text())
    for name, entry in manifest["files"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == entry["sha256"], name
    doc = json.loads((out / "results.json").read_text())
    assert sorted(p.stem for p in out.glob("*.npz")) == sorted(doc["controllers"])
    for name, s in doc["controllers"].items():
        assert len(SimResult.load(out / f"{name}.npz").t) == s["n"] == doc["reference"]["n"]
    return doc


def _debris(root):
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if ".vsa-staging-" in p.name
                  or p.name.endswith(".tmp"))


@pytest.fixture(scope="module")
def good_set(tmp_path_factory):
    """An earlier, good set of a 1.0 s run (unlike the 0.5 s runs below), with figures."""
    root = tmp_path_factory.mktemp("good")
    argv = [*CMD[:-3], "1.0", "--backend", "core", "--out", str(root / "res"), "--figures", str(root / "figs")]
    proc = subprocess.run(argv, capture_output=True, text=True, env=ENV)
    assert proc.returncode == 0, proc.stderr
    (root / "res" / "notes.txt").write_text("a file of the user's")
    return root


#: (signal, seconds after the staging folder appears): while simulating, writing, drawing, committing.
KILLS = [(signal.SIGTERM, 0.0), (signal.SIGTERM, 0.3), (signal.SIGTERM, 1.5), (signal.SIGTERM, 3.0),
         (signal.SIGTERM, 5.0), (signal.SIGINT, 1.0), (signal.SIGKILL, 0.05), (signal.SIGKILL, 1.5),
         (signal.SIGKILL, 3.5)]


@pytest.mark.slow
@pytest.mark.parametrize("sig, delay", KILLS, ids=[f"{signal.Signals(s).name}-{d}s" for s, d in KILLS])
def test_killed_reproduce_never_leaves_a_mix_of_two_runs(good_set, tmp_path, sig, delay):
    import shutil

    for d in ("res", "figs"):
        shutil.copytree(good_set / d, tmp_path / d)
    figs_before = _snapshot(tmp_path / "figs")
    argv = CMD + ["--out", str(tmp_path / "res"), "--figures", str(tmp_path / "figs")]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    end = time.time() + 120
    while time.time() < end and proc.poll() is None and not list((tmp_path / "res").glob(".vsa-staging-*")):
        time.sleep(0.002)
    time.sleep(delay)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    if proc.returncode != 0:
        assert proc.returncode in (-sig, 128 + sig, 130), (proc.returncode, err)
        if sig != signal.SIGKILL:
            assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    if (tmp_path / "res" / "manifest.json").exists():
        n = _consistent(tmp_path / "res")["reference"]["n"]                 # the old set or the new, whole
        figs = {k: v for k, v in _snapshot(tmp_path / "figs").items() if ".vsa-staging-" not in k}
        assert n in (51, 101) and (n == 51 or figs == figs_before)
    else:
        assert sig == signal.SIGKILL           # killed amid the renames: no set is claimed complete
    if sig != signal.SIGKILL:
        assert _debris(tmp_path) == []
    else:                                      # the next run removes a killed run's staging folder
        proc = subprocess.run(argv, capture_output=True, text=True, env=ENV)
        assert proc.returncode == 0 and _debris(tmp_path) == [] and _consistent(tmp_path / "res")
    assert (tmp_path / "res" / "notes.txt").read_text() == "a file of the user's"
