"""Real-time benchmark: every controller's step against the bare QP solve, in one run.

Run: ``make benchmark`` (this script first, then ``bench_horizon.py`` and ``bench_slmpc.py``), or
``.venv/bin/python benchmarks/bench_realtime.py [--quick]``. BLAS pinned to one thread; medians of
this one run; the ratios are what to compare across machines (absolute times drift 1.5-2x with the
load of a shared host). Prints:

* replayed states of the paper loop, cold solves: the numpy stages (linearize + discretize +
  condense) against the compiled ``build`` of :class:`vsa.fast.compiled.CompiledSLMPC`, and the
  SLMPC step, numpy and compiled, over the bare ``daqp.solve`` of the same QP (the controller's
  overhead around its solver);
* the closed loops (warm-started): SLMPC numpy and compiled, the RTI (feedback phase, total) and
  IPOPT, with the ratios RTI feedback / SLMPC, RTI total / SLMPC, IPOPT / SLMPC;
* the EKF's cost per sample against the SLMPC step;
* the compile time of the SLMPC stages at n_p = 20, 40, 80 (a fresh cache; not with ``--quick``);
* ``import vsa.core.slmpc`` + ``VSAModel()`` in a fresh process, and this process's peak memory.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

import daqp
import numpy as np
from threadpoolctl import threadpool_limits

from vsa.core.model import VSAModel
from vsa.core.nmpc import NMPC
from vsa.core.rti import RTI
from vsa.core.slmpc import SLMPC
from vsa.experiment import machine_name
from vsa.fast.compiled import CompiledRTI, CompiledSLMPC, CompileError
from vsa.lab.reference import paper_reference
from vsa.lab.simulate import simulate


def best_of(fn, repeats: int) -> float:
    """Fastest of ``repeats`` timings of ``fn()`` (s): removes preemption by other processes."""
    out = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t0)
    return out


def bare_solve(qp) -> None:
    """``daqp.solve`` on the QP's arrays, cold, nothing else."""
    daqp.solve(qp.H, qp.f, qp.A, qp.upper, qp.lower, np.zeros(qp.A.shape[0], dtype=np.intc), primal_tol=1e-8)


def fast_or_core(fast, core, model, **settings):
    """The compiled controller, or the core one when it cannot be built (the reason printed)."""
    try:
        return fast(model, **settings)
    except CompileError as exc:
        print(f"  {fast.__name__} unavailable ({exc}): timing {core.__name__}")
        return core(model, **settings)


def numpy_stages(mpc, x, u, r):
    """SLMPC's numpy stages 1-3 (``SLMPC.build_qp``, also on a compiled controller)."""
    return SLMPC.build_qp(mpc, x, u, r)[0]


def fresh_import_time(runs: int) -> float:
    """Seconds for ``import vsa.core.slmpc`` + ``VSAModel()`` in a new interpreter (model cache warm)."""
    code = ("import time; t = time.perf_counter(); import vsa.core.slmpc; from vsa.core.model import VSAModel; "
            "VSAModel(); print(time.perf_counter() - t)")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)      # warm the caches
    return statistics.median(float(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                                                  text=True).stdout) for _ in range(runs))


def ekf_times(model, res, idx, Ts: float) -> list[float] | None:
    """Seconds of one EKF step (predict + update) at the replayed states; None if the EKF does not import."""
    try:
        from vsa.lab.estimation import EKF
        ekf = EKF(model, Ts)
    except Exception as exc:                   # (the estimator is being rewritten elsewhere)
        print(f"  EKF unavailable ({type(exc).__name__}: {exc})")
        return None
    ekf.reset(res.x[0])
    out = []
    for k in idx:
        y = np.array([res.x[k][e.angle_index] if e.angle_index is not None else 0.0 for e in model.encoders])
        out.append(best_of(lambda y=y, u=res.u[k - 1]: ekf.step(y, u), 1))
    return out


def compile_times(model, horizons) -> None:
    """Generation + compilation of the SLMPC stages per horizon, in a fresh cache."""
    print("\ncompile time of the SLMPC stages (fresh cache; code generation + C compiler):")
    saved, (x0, u0) = os.environ.get("VSA_CACHE_DIR"), model.initial_state()
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["VSA_CACHE_DIR"] = tmp
        try:
            for n_p in horizons:
                t0 = time.perf_counter()
                mpc = CompiledSLMPC(model, horizon=n_p)
                cold = time.perf_counter() - t0
                t0 = time.perf_counter()
                CompiledSLMPC(model, horizon=n_p)
                hit = time.perf_counter() - t0
                r = np.tile([x0[0], 0.0], (n_p, 1))
                build = np.median([best_of(lambda c=mpc, r=r: c.build_qp(x0, u0, r), 20) for _ in range(5)])
                print(f"  n_p = {n_p:3d}: construction {cold:5.2f} s cold, {hit:5.2f} s from the cache; "
                      f"build {build * 1e6:7.1f} us")
        except CompileError as exc:
            print(f"  {exc}")
        finally:
            os.environ.pop("VSA_CACHE_DIR")
            if saved is not None:
                os.environ["VSA_CACHE_DIR"] = saved


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="a smoke run: short loops, few states and repetitions")
    ap.add_argument("--states", type=int, default=200, help="replayed states for the step/solve ratio")
    ap.add_argument("--repeats", type=int, default=5, help="timings per replayed state (fastest kept)")
    ap.add_argument("--ipopt-duration", type=float, default=3.0, help="seconds of the IPOPT loop")
    args = ap.parse_args()
    duration = 16.0
    if args.quick:
        args.states, args.repeats, args.ipopt_duration, duration = 10, 1, 0.2, 1.0
    m = VSAModel()
    ref = paper_reference(duration=duration)
    print(f"machine: {machine_name()}; BLAS 1 thread")
    with threadpool_limits(1):
        fast, rti = fast_or_core(CompiledSLMPC, SLMPC, m), fast_or_core(CompiledRTI, RTI, m)
        loops = {"SLMPC numpy": simulate(SLMPC(m), m, ref, warmup=5, progress=False),
                 f"SLMPC {fast.backend}": simulate(fast, m, ref, warmup=5, progress=False),
                 f"RTI {rti.backend}": simulate(rti, m, ref, warmup=5, progress=False)}
        ip = simulate(NMPC(m), m, paper_reference(duration=args.ipopt_duration), warmup=2, progress=False)
        res = loops["SLMPC numpy"]
        idx = np.linspace(1, ref.n - 1, args.states).astype(int)
        num, comp = SLMPC(m, warm_start=False), fast_or_core(CompiledSLMPC, SLMPC, m, warm_start=False)
        t = {k: [] for k in ("stages", "build", "numpy", "compiled", "bare")}
        for k in idx:
            x, up, r = res.x[k], res.u[k - 1], ref.window(k, 20)
            t["stages"].append(best_of(lambda x=x, up=up, r=r: numpy_stages(num, x, up, r), args.repeats))
            t["build"].append(best_of(lambda x=x, up=up, r=r: comp.build_qp(x, up, r), args.repeats))
            t["numpy"].append(best_of(lambda x=x, up=up, r=r: num.control(x, up, r), args.repeats))
            t["compiled"].append(best_of(lambda x=x, up=up, r=r: comp.control(x, up, r), args.repeats))
            qp = num.last_qp
            t["bare"].append(best_of(lambda qp=qp: bare_solve(qp), args.repeats))
        t_ekf = ekf_times(m, res, idx, ref.Ts)
    med = {k: float(np.median(v)) for k, v in t.items()}
    b = comp.backend
    print(f"\nreplayed {len(idx)} states of the paper loop, cold solves, fastest of {args.repeats}:")
    print(f"  numpy stages 1-3           median {med['stages'] * 1e6:8.1f} us")
    print(f"  {b + ' build':<26} median {med['build'] * 1e6:8.1f} us   "
          f"numpy / {b} = {med['stages'] / med['build']:.1f}x")
    print(f"  bare daqp.solve            median {med['bare'] * 1e6:8.1f} us")
    for name in ("numpy", "compiled"):
        label = f"SLMPC step, {'numpy' if name == 'numpy' else b}"
        per_state = np.median(np.array(t[name]) / np.array(t["bare"]))
        print(f"  {label:<26} median {med[name] * 1e6:8.1f} us   step / bare solve = {med[name] / med['bare']:.2f} "
              f"(median of the per-state ratios {per_state:.2f})")
    if t_ekf is not None:
        e = float(np.median(t_ekf))
        print(f"  EKF step (no disturbance)  median {e * 1e6:8.1f} us   EKF / SLMPC {b} step = "
              f"{e / med['compiled']:.2f}, / numpy step = {e / med['numpy']:.2f}")

    def loop_median(r, key=None) -> float:
        return float(np.nanmedian(r.compute_time if key is None else r.stage_times[key]))

    s_num, s = loop_median(loops["SLMPC numpy"]), loop_median(loops[f"SLMPC {fast.backend}"])
    rl = loops[f"RTI {rti.backend}"]
    fb, tot, ipt = loop_median(rl, "feedback"), loop_median(rl), loop_median(ip)
    print(f"\nclosed loops ({duration:g} s, warm-started; IPOPT over {args.ipopt_duration:g} s), median per sample:")
    print(f"  SLMPC numpy {s_num * 1e3:.3f} ms, SLMPC {fast.backend} {s * 1e3:.3f} ms, RTI ({rti.backend}) feedback "
          f"{fb * 1e3:.3f} ms, total {tot * 1e3:.3f} ms, IPOPT {ipt * 1e3:.2f} ms")
    print(f"  RTI feedback / SLMPC = {fb / s:.2f}; RTI total / SLMPC = {tot / s:.2f}; IPOPT / SLMPC = {ipt / s:.0f}")
    for name, r in (*loops.items(), ("IPOPT", ip)):
        statuses = sorted(set(r.status.tolist()))
        print(f"  {name}: p99 {np.percentile(r.compute_time, 99) * 1e3:.3f} ms, statuses {statuses}")
    if not args.quick:
        compile_times(m, (20, 40, 80))
    print(f"\nimport vsa.core.slmpc + VSAModel() in a fresh process (warm cache): "
          f"{fresh_import_time(1 if args.quick else 3):.2f} s")
    print(f"peak memory of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
