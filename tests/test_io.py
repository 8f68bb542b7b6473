"""Tests of vsa.io: paths resolved before the guards, a set renamed in as one, foreign files untouched."""
import hashlib
import json
import os
import signal
import stat
import subprocess
import sys

import pytest

from vsa.io import OptionError, StagedSet, output_dir, output_file, resolved, signals_deferred


def _tree(folder):
    """Every file under ``folder`` with its bytes (the staging folders included)."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _write_set(dirs, manifest, files, stale=()):
    """Stage ``files`` ({option: {name: bytes}}) and commit them."""
    with StagedSet(dirs, manifest) as st:
        for option, named in files.items():
            for name, data in named.items():
                (st.folder(option) / name).write_bytes(data)
        st.commit({"run": "test"}, stale)


def test_out_dotdot_of_the_current_folder_is_caught_as_the_current_folder(tmp_path, monkeypatch):
    work = tmp_path / "work"
    (work / "sub").mkdir(parents=True)
    monkeypatch.chdir(work)
    for path in (".", f"../{work.name}", "sub/..", str(work), str(tmp_path), "/"):
        with pytest.raises(OptionError, match="the current folder") as info:
            output_dir(path, "out")
        assert info.value.option == "out" and "\n" not in str(info.value)
    assert output_dir("sub/../results", "out") == work / "results"        # resolved, not compared as text


def test_a_symlink_loop_is_refused_in_one_line(tmp_path):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    for path in (tmp_path / "a", tmp_path / "a" / "res"):
        with pytest.raises(OptionError, match="cannot be resolved") as info:
            output_dir(path, "out")
        assert "\n" not in str(info.value) and info.value.option == "out"
    with pytest.raises(OptionError, match="must be a path"):
        resolved("", "out")


def test_a_file_in_the_way_is_refused(tmp_path):
    (tmp_path / "f.txt").write_text("x")
    for path in (tmp_path / "f.txt", tmp_path / "f.txt" / "sub"):
        with pytest.raises(OptionError, match="is not a folder"):
            output_dir(path, "out")
    assert output_dir(tmp_path / "new" / "deeper", "out") == tmp_path / "new" / "deeper"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.txt"]              # checking made nothing


def test_an_unwritable_folder_is_refused_before_any_work(tmp_path):
    target = output_dir("/proc/vsa-results", "out")             # passes the path checks ...
    with pytest.raises(OptionError, match="cannot write in /proc/vsa-results"):
        with StagedSet({"out": target}, target / "manifest.json"):      # ... not the first write
            pytest.fail("entered")
    with pytest.raises(OptionError, match="cannot write"):
        output_file("/proc/vsa.csv", "--out")


def test_the_sweep_file_itself_is_not_an_output(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("base: {}\n")
    (tmp_path / "link.csv").symlink_to(cfg)
    for path in (cfg, tmp_path / "link.csv", tmp_path / "x" / ".." / "c.yaml"):
        with pytest.raises(OptionError, match="the sweep file itself"):
            output_file(path, "--out", protect=(cfg,))
    with pytest.raises(OptionError, match="is a folder"):
        output_file(tmp_path, "--out")
    assert output_file(tmp_path / "new" / "s.csv", "--out") == tmp_path / "new" / "s.csv"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml", "link.csv"]   # the probe is gone


def test_a_set_touches_nothing_else_and_keeps_the_folders_mode_owner_and_inode(tmp_path):
    out, figs = tmp_path / "res", tmp_path / "figs"
    out.mkdir()
    (out / "notes.txt").write_text("a file of the user's")
    (out / "sub").mkdir()
    (out / "sub" / "x").write_text("also the user's")
    (out / "a.npz").write_bytes(b"earlier run")
    os.chmod(out, 0o2750)                                        # drwxr-s---
    if os.geteuid() == 0:
        os.chown(out, 0, 65534)                                  # root:nogroup
    before = out.stat()
    _write_set({"out": out, "figures": figs}, out / "manifest.json",
               {"out": {"a.npz": b"new a", "results.json": b"{}"}, "figures": {"fig3.png": b"png"}})
    after = out.stat()
    assert (stat.S_IMODE(after.st_mode), after.st_uid, after.st_gid, after.st_ino, after.st_dev) == \
        (stat.S_IMODE(before.st_mode), before.st_uid, before.st_gid, before.st_ino, before.st_dev)
    assert stat.S_IMODE(after.st_mode) == 0o2750
    tree = _tree(out)
    assert tree["notes.txt"] == b"a file of the user's" and tree["sub/x"] == b"also the user's"
    assert tree["a.npz"] == b"new a" and sorted(tree) == ["a.npz", "manifest.json", "notes.txt", "results.json",
                                                          "sub/x"]
    manifest = json.loads(tree["manifest.json"])
    assert set(manifest["files"]) == {"a.npz", "results.json", "../figs/fig3.png"}
    for name, entry in manifest["files"].items():               # the hashes are the files'
        data = (out / name).read_bytes()
        assert entry == {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
    assert manifest["provenance"] == {"run": "test"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figs", "res"]     # no staging folder left


def test_the_same_folder_for_both_options_is_one_staging_folder(tmp_path):
    out = tmp_path / "res"
    _write_set({"out": out, "figures": out}, out / "manifest.json",
               {"out": {"results.json": b"{}"}, "figures": {"fig3.png": b"png"}})
    assert sorted(p.name for p in out.iterdir()) == ["fig3.png", "manifest.json", "results.json"]


def test_stale_members_of_the_earlier_set_are_removed_foreign_files_not(tmp_path):
    out = tmp_path / "res"
    out.mkdir()
    (out / "rti.npz").write_bytes(b"earlier run")
    (out / "mine.npz").write_bytes(b"the user's")
    _write_set({"out": out}, out / "manifest.json", {"out": {"slmpc.npz": b"new"}},
               stale=[out / "slmpc.npz", out / "rti.npz", out / "nmpc.npz"])
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "mine.npz", "slmpc.npz"]


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt, SystemExit])
def test_without_a_commit_the_earlier_set_stays_and_new_folders_go(tmp_path, exc):
    out = tmp_path / "res"
    out.mkdir()
    (out / "a.npz").write_bytes(b"earlier run")
    (out / "manifest.json").write_text("{}")
    before = _tree(out)
    with pytest.raises(exc):
        with StagedSet({"out": out, "figures": tmp_path / "new" / "figs"}, out / "manifest.json") as st:
            (st.folder("out") / "a.npz").write_bytes(b"new")
            (st.folder("figures") / "fig3.png").write_bytes(b"new")
            raise exc()
    assert _tree(out) == before and sorted(p.name for p in tmp_path.iterdir()) == ["res"]


def test_the_staging_folder_of_a_killed_run_is_removed_a_live_ones_kept(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    out = tmp_path / "res"
    (out / f".vsa-staging-{dead}-abcd").mkdir(parents=True)
    (out / f".vsa-staging-{dead}-abcd" / "slmpc.npz").write_bytes(b"half")
    (out / f".vsa-staging-{os.getppid()}-abcd").mkdir()          # a live process's (pytest's parent)
    _write_set({"out": out}, out / "manifest.json", {"out": {"slmpc.npz": b"new"}})
    assert sorted(p.name for p in out.iterdir()) == [f".vsa-staging-{os.getppid()}-abcd", "manifest.json",
                                                     "slmpc.npz"]


def test_a_mount_point_is_written_into_not_replaced(tmp_path):
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here")
    try:
        (mnt / "foreign").write_text("x")
        ino = mnt.stat().st_ino
        _write_set({"out": mnt, "figures": mnt / "figs"}, mnt / "manifest.json",
                   {"out": {"results.json": b"{}"}, "figures": {"fig3.png": b"png"}})
        assert mnt.stat().st_ino == ino and os.path.ismount(mnt)
        assert sorted(p.name for p in mnt.iterdir()) == ["figs", "foreign", "manifest.json", "results.json"]
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def test_signals_are_held_back_during_the_block_then_delivered():
    before = signal.getsignal(signal.SIGINT)
    reached = []
    with pytest.raises(KeyboardInterrupt):
        with signals_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):                                # the handler would run here
                reached.append(1)
    assert len(reached) == 1000 and signal.getsignal(signal.SIGINT) is before


def test_an_interrupt_amid_the_set_up_leaves_nothing_behind(tmp_path, monkeypatch):
    import tempfile

    real, calls = tempfile.mkdtemp, []

    def second_is_interrupted(*a, **k):
        calls.append(1)
        if len(calls) == 2:                                      # the figures' staging folder
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(tempfile, "mkdtemp", second_is_interrupted)
    with pytest.raises(KeyboardInterrupt):
        with StagedSet({"out": tmp_path / "res", "figures": tmp_path / "figs"}, tmp_path / "res" / "manifest.json"):
            pytest.fail("entered")
    assert list(tmp_path.iterdir()) == []
