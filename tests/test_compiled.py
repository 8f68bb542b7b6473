"""vsa.fast.compiled: the generated SLMPC and RTI stages against the numpy/CasADi ones; compilation and its cache.

Compiles are slow (2-5 s): the paper's CompiledSLMPC and CompiledRTI are compiled once into one
session cache; the other configurations run the same generated function in CasADi's virtual
machine (``compiled_function`` replaced by the identity); the compiler tests use a tiny function.
"""
import os
import shutil
import stat
import subprocess
import sys
import textwrap

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from vsa.core.model import VSAModel
from vsa.core.rti import RTI
from vsa.core.slmpc import SLMPC
from vsa.fast import compiled
from vsa.fast.compiled import (
    EXPM_TOL,
    CompiledRTI,
    CompiledSLMPC,
    CompileError,
    compile_library,
    compiler,
    taylor_error_bound,
    taylor_parameters,
    zoh_taylor,
)
from vsa.lab.reference import paper_reference
from vsa.lab.robots import NoWheelVSAModel
from vsa.lab.simulate import simulate

CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")

#: The old code's compiled closed loop (/tmp/old results/slmpc.npz, `make figures`): u at samples 100, 250.
OLD_U = {100: [0.6212459671106588, -0.19170015393825968, -0.8545121795871073],
         250: [0.7824395580013292, -0.0785602418892122, -0.2977085153100056]}


@pytest.fixture(scope="module")
def model():
    return VSAModel()


@pytest.fixture(scope="session")
def session_cache(tmp_path_factory):
    """The one compiled cache the tests share."""
    return tmp_path_factory.mktemp("vsa-cache")


@pytest.fixture(scope="module")
def paper_slmpc(model, session_cache):
    if CC is None:
        pytest.skip("no C compiler")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VSA_CACHE_DIR", str(session_cache))
        return CompiledSLMPC(model)


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VSA_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("VSA_NO_CACHE", raising=False)
    return tmp_path / "cache"


@pytest.fixture
def vm(monkeypatch):
    """CompiledSLMPC runs its generated function in CasADi's virtual machine (no compile)."""
    monkeypatch.setattr(compiled, "compiled_function", lambda f: f)


@pytest.fixture(scope="module")
def loop_states(model):
    """(x, u_prev, r) at 20 states of a 1 s closed loop of the numpy SLMPC, and the start."""
    ref = paper_reference(duration=1.0)
    res = simulate(SLMPC(model), model, ref, progress=False)
    x0, u0 = model.initial_state()
    return [(x0, u0, ref.window(0, 20))] + [(res.x[k], res.u[k - 1], ref.window(k, 20))
                                            for k in np.linspace(1, ref.n - 1, 20).astype(int)]


def numpy_qp(mpc, x, u, r):
    """The numpy stages' QP (SLMPC.build_qp) and its linear term for r = 0 (the scale of f)."""
    return SLMPC.build_qp(mpc, x, u, r)[0], SLMPC.build_qp(mpc, x, u, np.zeros_like(r))[0].f


def assert_qp_close(mpc, x, u, r, rtol=1e-10):
    """The compiled QP equals the numpy one, every array to ``rtol`` of its largest entry.

    ``f`` = Y'Q(e_free - r) nearly cancels at rest: its scale is the larger of f and its r = 0 part.
    """
    got, times = mpc.build_qp(x, u, r)
    assert list(times) == ["build"]
    ref, f_free = numpy_qp(mpc, x, u, r)
    for name in ("H", "A", "lower", "upper"):
        a, b = getattr(ref, name), getattr(got, name)
        fin = np.isfinite(a)
        assert a.shape == b.shape and np.array_equal(fin, np.isfinite(b)) and np.array_equal(a[~fin], b[~fin])
        assert np.max(np.abs(a[fin] - b[fin]), initial=0.0) <= rtol * np.max(np.abs(a[fin])), name
    assert np.max(np.abs(ref.f - got.f)) <= rtol * max(np.max(np.abs(ref.f)), np.max(np.abs(ref.f - f_free)))
    assert got.blocks == ref.blocks


# --------------------------------------------------------------------------------------
# The discretization
# --------------------------------------------------------------------------------------
def test_taylor_parameters_meet_the_bound():
    for theta in (0.1, 1.0, 2.0, 10.0):
        m, s = taylor_parameters(theta)
        assert taylor_error_bound(theta, m, s) <= EXPM_TOL / 4
        assert taylor_error_bound(theta, m - 1, s) > EXPM_TOL / 4          # fewer products fail
        assert s == 0 or taylor_error_bound(theta, m, s - 1) > EXPM_TOL / 4
    assert taylor_error_bound(100.0, 4, 0) == np.inf


@pytest.mark.parametrize("seed", range(3))
def test_zoh_taylor_matches_scipy_expm_at_theta_max(seed):
    """Random augmented matrices with ||A h||_1 = theta_max: 1e-13 relative, column by column."""
    rng = np.random.default_rng(seed)
    n, k, h, theta_max = 6, 3, 0.01, 2.0
    As = rng.standard_normal((n, n))                       # balanced, ||As h||_1 = theta_max
    As *= theta_max / (np.abs(As).sum(axis=0).max() * h)
    scale = 2.0 ** rng.integers(-3, 4, n)
    A = scale[:, None] * As / scale[None, :]               # S As S^-1: unbalanced
    G = rng.standard_normal((n, k)) * 50.0
    A_d, G_d, th = zoh_taylor(ca.DM(A), ca.DM(G), h, *taylor_parameters(theta_max), scale=scale)
    M = np.zeros((n + k, n + k))
    M[:n, :n], M[:n, n:] = A, G
    E = scipy.linalg.expm(M * h)
    assert float(th) == pytest.approx(theta_max, rel=1e-14)
    assert np.abs(np.array(A_d) - E[:n, :n]).max() <= 1e-13 * np.abs(E[:n, :n]).max()
    for j in range(k):
        assert np.abs(np.array(G_d)[:, j] - E[:n, n + j]).max() <= 1e-13 * np.abs(E[:n, n + j]).max()


# --------------------------------------------------------------------------------------
# CompiledSLMPC
# --------------------------------------------------------------------------------------
def test_compiled_slmpc_equals_numpy_slmpc_over_the_paper_loop(model, paper_slmpc):
    """>= 200 samples of the paper reference: the same inputs (1e-9 A), every status equal; the old code's."""
    ref = paper_reference(duration=2.5)
    paper_slmpc.reset()
    res = simulate(paper_slmpc, model, ref, progress=False)
    base = simulate(SLMPC(model), model, ref, progress=False)
    assert ref.n >= 200 and paper_slmpc.n_fallback == 0 and paper_slmpc.backend == "compiled"
    assert np.abs(res.u - base.u).max() <= 1e-9
    assert res.status.tolist() == base.status.tolist() and set(res.status) == {"optimal"}
    assert "build" in res.stage_times and "linearize" not in res.stage_times
    for k, u in OLD_U.items():
        np.testing.assert_allclose(res.u[k], u, rtol=0, atol=1e-9)


def test_compiled_qp_equals_the_numpy_qp(paper_slmpc, loop_states):
    for x, u, r in loop_states:
        assert_qp_close(paper_slmpc, x, u, r)
    assert paper_slmpc.theta <= paper_slmpc.theta_max


def test_qp_buffers_are_reused(paper_slmpc, loop_states):
    (x0, u0, r0), (x1, u1, r1) = loop_states[0], loop_states[5]
    q0 = paper_slmpc.build_qp(x0, u0, r0)[0]
    H0 = q0.H.copy()
    q1 = paper_slmpc.build_qp(x1, u1, r1)[0]
    assert q1 is q0 and not np.array_equal(H0, q1.H)


def test_theta_beyond_theta_max_runs_the_numpy_stages(paper_slmpc, loop_states, monkeypatch):
    x, u, r = loop_states[3]
    monkeypatch.setattr(paper_slmpc, "theta_max", 1e-3)
    n = paper_slmpc.n_fallback
    qp, times = paper_slmpc.build_qp(x, u, r)
    assert paper_slmpc.n_fallback == n + 1 and paper_slmpc.theta > 1e-3 and "linearize" in times
    ref = numpy_qp(paper_slmpc, x, u, r)[0]
    assert np.array_equal(qp.H, ref.H) and np.array_equal(qp.f, ref.f)


def test_disturbances_run_the_numpy_stages(model, paper_slmpc, loop_states):
    x, u, r = loop_states[4]
    ref = SLMPC(model)
    for name, value in (("disturbance", np.linspace(-1, 1, model.n_x)), ("output_disturbance", np.array([0.01, 0.1]))):
        for ctrl in (paper_slmpc, ref):
            ctrl.reset()
            setattr(ctrl, name, value)
        np.testing.assert_array_equal(paper_slmpc.control(x, u, r), ref.control(x, u, r))
        assert "linearize" in paper_slmpc.diagnostics.times
    paper_slmpc.reset()


def test_blocks_are_refused(model):
    with pytest.raises(ValueError, match="blocks"):
        CompiledSLMPC(model, blocks=5)


@pytest.mark.parametrize("overrides", [{"input_weight": "absolute"}, {"horizon": 2}, {"horizon": 7},
                                       {"Ts": 0.002, "horizon": 10}, {"Ts": 0.05, "horizon": 10}])
def test_generated_qp_equals_numpy_qp_other_settings(model, loop_states, vm, overrides):
    mpc = CompiledSLMPC(model, **overrides)
    assert taylor_error_bound(mpc.theta_max, mpc.order, mpc.squarings) <= EXPM_TOL
    n_p = mpc.horizon
    for x, u, r in loop_states[::4]:
        assert_qp_close(mpc, x, u, np.resize(r, (n_p, 2)))
    assert mpc.n_fallback == 0


def test_generated_qp_second_robot(vm):
    """Generic in the model: the robot without a wheel (other n_x, n_u, constraint rows)."""
    m = NoWheelVSAModel()
    mpc = CompiledSLMPC(m, horizon=8, R=(1e-3,) * m.n_u)
    x0, u0 = m.initial_state()
    rng = np.random.default_rng(2)
    for _ in range(3):
        assert_qp_close(mpc, x0 + 0.05 * rng.standard_normal(m.n_x), u0 + 0.01 * rng.standard_normal(m.n_u),
                        np.tile([x0[0] + 0.1, 0.0], (8, 1)))


# --------------------------------------------------------------------------------------
# CompiledRTI
# --------------------------------------------------------------------------------------
def test_compiled_rti_equals_rti(model, session_cache, monkeypatch):
    if CC is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("VSA_CACHE_DIR", str(session_cache))
    fast, base = CompiledRTI(model), RTI(model)
    assert fast.backend == "compiled" and isinstance(fast.linearizer(), ca.Function)
    ref = paper_reference(duration=1.0)
    a, b = simulate(fast, model, ref, progress=False), simulate(base, model, ref, progress=False)
    assert np.abs(a.u - b.u).max() <= 1e-12 and a.status.tolist() == b.status.tolist()
    Z, w = np.hstack([b.x[30:50], b.u[30:50]]).T, np.linspace(-0.1, 0.1, model.n_x)   # one trajectory
    for p, q in zip(fast.linearizer()(Z, w), RTI.linearizer(base)(Z, w)):
        assert np.abs(np.array(p) - np.array(q)).max() <= 1e-12 * np.abs(np.array(q)).max()


# --------------------------------------------------------------------------------------
# Compilation and the cache
# --------------------------------------------------------------------------------------
def tiny() -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function("vsa_test_tiny", [x], [ca.sin(x) * 2 + x[0] * x[1]])


def script(path, body: str) -> str:
    """An executable shell script (a stand-in compiler); returns its path."""
    path.write_text("#!/bin/sh\n" + textwrap.dedent(body))
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return str(path)


def logging_cc(tmp_path) -> str:
    """A compiler that appends its arguments to ``cc.log``, then runs the real one."""
    return script(tmp_path / "logcc", f'echo "$@" >> {tmp_path}/cc.log\nexec {CC} "$@"\n')


def evaluates(path) -> bool:
    f = ca.external("vsa_test_tiny", str(path))
    return bool(np.allclose(np.array(f([0.3, -0.5])).ravel(), np.array(tiny()([0.3, -0.5])).ravel(), atol=1e-15))


@needs_cc
def test_library_is_cached_and_reused(tmp_path, monkeypatch, private_cache):
    monkeypatch.setenv("CC", logging_cc(tmp_path))
    first = compile_library(tiny())
    second = compile_library(tiny())
    assert first == second and first.parent == private_cache / "compiled" and evaluates(first)
    assert len((tmp_path / "cc.log").read_text().splitlines()) == 1      # compiled once
    assert not list(first.parent.glob(".build-*"))                        # the build folder removed


@needs_cc
def test_compiler_given_as_command_line(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", f"{logging_cc(tmp_path)} -std=c99 -DVSA_TEST='1 2'")
    cmd = compiler()
    assert cmd[1:] == ["-std=c99", "-DVSA_TEST=1 2"]
    lib = compile_library(tiny())
    assert evaluates(lib) and "-std=c99" in (tmp_path / "cc.log").read_text()
    monkeypatch.setenv("CC", CC)
    assert compile_library(tiny()) != lib                                 # another compiler, another key


def test_missing_compiler_is_a_compile_error(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc -O1")
    with pytest.raises(CompileError, match="CC='/nonexistent/cc -O1' not found"):
        compiler()
    monkeypatch.delenv("CC")
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(CompileError, match="no C compiler"):
        compile_library(tiny())


def test_compile_error_is_the_first_line_of_stderr(tmp_path, monkeypatch, private_cache):
    monkeypatch.setenv("CC", script(tmp_path / "badcc", "echo >&2\necho 'boom: first line' >&2\necho 'second' >&2\n"
                                                          "exit 1\n"))
    with pytest.raises(CompileError, match=r"failed: boom: first line$"):
        compile_library(tiny())
    assert not list((private_cache / "compiled").iterdir())              # no build folder, no entry


def test_garbage_compiler_output_is_a_compile_error(tmp_path, monkeypatch, private_cache):
    monkeypatch.setenv("CC", script(tmp_path / "junkcc", 'while [ $# -gt 1 ]; do [ "$1" = -o ] && out=$2; shift; done\n'
                                                           'head -c 3000 /dev/urandom > "$out"\n'))
    with pytest.raises(CompileError, match="not an ELF shared library"):
        compile_library(tiny())
    assert not list((private_cache / "compiled").iterdir())


def isolated(code: str, env: dict) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter: a crash (SIGBUS) is a failed test, not a dead session."""
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=env,
                          timeout=120)


@needs_cc
def test_truncated_compiler_output_is_a_compile_error_not_a_crash(tmp_path, monkeypatch):
    cut = script(tmp_path / "cutcc", f'{CC} "$@" || exit 1\n'
                                     'while [ $# -gt 1 ]; do [ "$1" = -o ] && out=$2; shift; done\n'
                                     'head -c 2000 "$out" > "$out.part" && mv "$out.part" "$out"\n')
    monkeypatch.setenv("CC", cut)
    proc = isolated("""
        import casadi as ca
        from vsa.fast.compiled import CompileError, compile_library
        x = ca.SX.sym("x", 2)
        try:
            compile_library(ca.Function("vsa_test_tiny", [x], [ca.sin(x) * 2 + x[0] * x[1]]))
        except CompileError as exc:
            print(exc)
        """, dict(os.environ))
    assert proc.returncode == 0, proc.stderr
    assert "truncated" in proc.stdout


def replace_file(path, data: bytes) -> None:
    """Replace ``path`` by a new file (its old inode, mapped by this process, stays whole)."""
    (path.parent / "new").write_bytes(data)
    os.replace(path.parent / "new", path)


TINY_IN_A_FRESH_PROCESS = """
    import casadi as ca, numpy as np
    from vsa.fast.compiled import CompileError, compile_library
    x = ca.SX.sym("x", 2)
    tiny = ca.Function("vsa_test_tiny", [x], [ca.sin(x) * 2 + x[0] * x[1]])
    try:
        lib = compile_library(tiny)
    except CompileError as exc:
        print("CompileError:", exc)
    else:
        f = ca.external("vsa_test_tiny", str(lib))
        print(lib, bool(np.allclose(np.array(f([0.3, -0.5])), np.array(tiny([0.3, -0.5])), atol=1e-15)))
    """


@needs_cc
def test_truncated_cached_library_is_rebuilt_not_a_crash(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", logging_cc(tmp_path))
    lib = compile_library(tiny())
    whole = lib.read_bytes()
    replace_file(lib, whole[:len(whole) // 3])      # a full disk, a killed copy: the old code died of SIGBUS here
    proc = isolated(TINY_IN_A_FRESH_PROCESS, dict(os.environ))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [str(lib), "True"] and lib.read_bytes() == whole
    assert len((tmp_path / "cc.log").read_text().splitlines()) == 2      # rebuilt


@needs_cc
def test_cached_library_without_the_function_is_removed(tmp_path, monkeypatch):
    lib = compile_library(tiny())
    x = ca.SX.sym("x")
    other = compile_library(ca.Function("vsa_test_other", [x], [x + 1]))
    replace_file(lib, other.read_bytes())
    replace_file(lib.with_name(lib.name + ".sha256"), other.with_name(other.name + ".sha256").read_bytes())
    proc = isolated(TINY_IN_A_FRESH_PROCESS, dict(os.environ))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("CompileError: the compiled library cannot be loaded") and not lib.exists()
    assert "undefined symbol: vsa_test_tiny" in proc.stdout
    proc = isolated(TINY_IN_A_FRESH_PROCESS, dict(os.environ))
    assert proc.stdout.split() == [str(lib), "True"]                     # and rebuilt next time


def test_unusable_cache_folder_is_a_compile_error(private_cache, monkeypatch):
    monkeypatch.setenv("CC", "sh")                 # any program: the cache is refused before it runs
    private_cache.write_text("")
    with pytest.raises(CompileError, match="is a file"):
        compile_library(tiny())
    private_cache.unlink()
    private_cache.mkdir()
    private_cache.chmod(0o770)
    with pytest.raises(CompileError, match="can be written by other users"):
        CompiledSLMPC(VSAModel(), horizon=2)


def test_noexec_cache_folder_is_refused_with_reason(tmp_path, monkeypatch):
    from test_cache import tmpfs

    monkeypatch.setenv("CC", "sh")
    with tmpfs(tmp_path / "noexec", "noexec") as mnt:
        monkeypatch.setenv("VSA_CACHE_DIR", str(mnt / "vsa"))
        with pytest.raises(CompileError, match="mounted noexec.*VSA_CACHE_DIR"):
            compile_library(tiny())


@needs_cc
def test_VSA_NO_CACHE_compiles_into_a_temporary_folder(private_cache, monkeypatch):
    monkeypatch.setenv("VSA_NO_CACHE", "1")
    lib = compile_library(tiny())
    assert evaluates(lib) and private_cache not in lib.parents and not private_cache.exists()
    monkeypatch.setenv("VSA_NO_CACHE", "sometimes")
    with pytest.raises(ValueError, match="VSA_NO_CACHE='sometimes'"):
        compile_library(tiny())
