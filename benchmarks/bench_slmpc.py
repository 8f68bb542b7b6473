"""Benchmark of SLMPC: one step by stage (the numpy stages the book teaches), the 16 s loop, DAQP vs CVXPY.

Run: ``make benchmark`` (or ``.venv/bin/python benchmarks/bench_slmpc.py [--quick]``). BLAS is pinned
to one thread; all numbers are medians measured in this one run. The per-stage times and QP
iterations are what :func:`vsa.lab.simulate.simulate` records from the controller's diagnostics
(``SimResult.stage_times``, ``SimResult.iterations``).
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from vsa.core.model import VSAModel
from vsa.core.slmpc import SLMPC
from vsa.experiment import machine_name
from vsa.lab.reference import paper_reference
from vsa.lab.simulate import simulate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="a smoke run: a 1 s loop, few replayed steps")
    ap.add_argument("--repeats", type=int, default=3, help="closed-loop repetitions")
    ap.add_argument("--cvxpy-steps", type=int, default=150, help="steps replayed with CVXPY")
    args = ap.parse_args()
    duration = 16.0
    if args.quick:
        args.repeats, args.cvxpy_steps, duration = 1, 5, 1.0
    model = VSAModel()
    ref = paper_reference(duration=duration)
    with threadpool_limits(1):
        blas = [(i["internal_api"], i["num_threads"]) for i in threadpool_info()]
        walls = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            res = simulate(SLMPC(model), model, ref, warmup=5, progress=False)
            walls.append(time.perf_counter() - t0)
        print(f"machine: {machine_name()}; BLAS {blas}")
        print(f"{duration:g} s closed loop, numpy stages ({ref.n} steps, plant RK4 x2): wall median "
              f"{statistics.median(walls):.3f} s over {args.repeats} runs")
        for k in ("linearize", "discretize", "condense", "solve", "total"):
            v = res.stage_times[k] * 1e6
            print(f"  {k:>10}: median {np.median(v):7.1f} us   p95 {np.percentile(v, 95):7.1f} us")
        it = res.iterations
        print(f"  QP iterations: median {np.median(it):.0f}, max {it.max()}")
        # DAQP vs CVXPY on the same states (replayed from the closed loop), cold starts
        idx = np.linspace(0, ref.n - 1, args.cvxpy_steps).astype(int)
        fast, slow = SLMPC(model, warm_start=False), SLMPC(model, solver="cvxpy")
        tf, tc, diff = [], [], []
        u_init = model.initial_state()[1]
        for k in idx:
            x, up, r = res.x[k], res.u[k - 1] if k else u_init, ref.window(k, fast.horizon)
            t0 = time.perf_counter()
            a = fast.control(x, up, r)
            tf.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            b = slow.control(x, up, r)
            tc.append(time.perf_counter() - t0)
            diff.append(np.abs(a - b).max())
        mf, mc = np.median(tf), np.median(tc)
        print(f"replayed {len(idx)} steps, cold start: DAQP median {mf * 1e3:.3f} ms, CVXPY (Clarabel) "
              f"median {mc * 1e3:.3f} ms, CVXPY/DAQP = {mc / mf:.0f}x; largest input difference {max(diff):.2e} A")


if __name__ == "__main__":
    main()
