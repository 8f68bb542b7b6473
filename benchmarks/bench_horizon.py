"""Benchmark of long horizons: the cost against n_p of the dense, the structured (HPIPM) and the blocked QP.

Book chapter: ``book/10_sampling_time.ipynb``.

Run: ``.venv/bin/python benchmarks/bench_horizon.py [--quick]``. BLAS is pinned to one thread; all
numbers are medians (and p99) of this one run, on states replayed from short SLMPC loops around the
reference's +20 deg step at 1 s. The three controllers solve the same states:

* dense -- :class:`vsa.core.slmpc.SLMPC`, the condensed QP and DAQP (cold here);
* structured -- :class:`vsa.fast.structured.StructuredSLMPC`, the stage-wise QP and HPIPM;
* blocked -- ``SLMPC(blocks=10)``, the dense QP in the increments of 10 blocks growing from one
  sample (:func:`vsa.core.slmpc.growing_blocks`): a different, restricted controller.

1. Ts = 10 ms, n_p in {10, 20, 40, 80, 160}: the QP's formation + solve (the linearization and
   discretization, common to all, excluded), each state the best of ``--repeats``; the growth
   exponents (log-log slopes over n_p = 20 ... 160).
2. Ts = 2 ms, n_p = 100 (the 200 ms horizon of chapter 10): the whole step replayed in sequence,
   DAQP warm-started as in the loop; median, p99 and whether p99 < Ts.
"""
from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from threadpoolctl import threadpool_limits

from vsa.core.model import VSAModel
from vsa.core.slmpc import SLMPC
from vsa.fast.structured import StructuredSLMPC
from vsa.lab.reference import paper_reference
from vsa.lab.simulate import simulate

HORIZONS = (10, 20, 40, 80, 160)
NAMES = ("dense", "structured", "blocked")


def controllers(m, Ts: float, n_p: int, blocks: int, warm_start: bool) -> dict:
    return {"dense": SLMPC(m, Ts=Ts, horizon=n_p, warm_start=warm_start),
            "structured": StructuredSLMPC(m, Ts=Ts, horizon=n_p),
            "blocked": SLMPC(m, Ts=Ts, horizon=n_p, blocks=min(blocks, n_p), warm_start=warm_start)}


def qp_time(ctrl) -> float:
    """The last step's QP formation + solve (s), from the controller's diagnostics."""
    t = ctrl.diagnostics.times
    return t.get("condense", 0.0) + t.get("stages", 0.0) + t["solve"]


def loop_states(m, Ts: float, horizon: int, duration: float, start: float):
    """States, previous inputs and sample indices of a closed SLMPC loop from ``start`` s on."""
    ref = paper_reference(Ts, duration)
    res = simulate(SLMPC(m, Ts=Ts, horizon=horizon), m, ref, progress=False)
    u_init = m.initial_state()[1]
    return ref, [(res.x[k], res.u[k - 1] if k else u_init, k) for k in range(int(round(start / Ts)), ref.n)], res


def scan(m, ref, states, repeats: int, blocks: int) -> tuple[dict, dict]:
    """Per formulation and horizon: the median over the states of the best of ``repeats`` timings; input gaps."""
    times, gaps = {name: {} for name in NAMES}, {}
    for n_p in HORIZONS:
        ctrl = controllers(m, ref.Ts, n_p, blocks, warm_start=False)
        best = {name: [] for name in NAMES}
        g_hpipm, g_blocked, fails = [], [], 0
        for x, u, k in states:
            r, u0 = ref.window(k, n_p), {}
            for name, c in ctrl.items():
                ts = []
                for _ in range(repeats):
                    u0[name] = c.control(x, u, r)
                    ts.append(qp_time(c))
                best[name].append(min(ts))
            if all(c.diagnostics.status == "optimal" for c in ctrl.values()):
                g_hpipm.append(np.abs(u0["structured"] - u0["dense"]).max())
                g_blocked.append(np.abs(u0["blocked"] - u0["dense"]).max())
            else:
                fails += 1
        for name in NAMES:
            times[name][n_p] = float(np.median(best[name]))
        gaps[n_p] = (max(g_hpipm, default=np.nan), np.median(g_blocked) if g_blocked else np.nan,
                     max(g_blocked, default=np.nan), fails, len(states))
    return times, gaps


def exponent(times: dict) -> float:
    ns = np.array([n for n in HORIZONS if n >= 20])
    return float(np.polyfit(np.log(ns), np.log([times[n] for n in ns]), 1)[0])


def real_time_case(m, Ts: float, n_p: int, duration: float, blocks: int) -> None:
    """The whole step at Ts = 2 ms, n_p = 100, replayed in sequence (warm starts as in the loop)."""
    ref, states, res = loop_states(m, Ts, n_p, duration, min(0.9, duration / 2))
    ctrl = controllers(m, Ts, n_p, blocks, warm_start=True)
    print(f"\nblocks at n_p = {n_p}: {list(ctrl['blocked'].settings.blocks)}")
    wall = {name: [] for name in NAMES}
    iters = {name: [] for name in NAMES}
    not_opt = dict.fromkeys(NAMES, 0)
    parts = {"linearize + discretize": [], "stage data": [], "HPIPM": []}
    for x, u, k in states:
        r = ref.window(k, n_p)
        for name, c in ctrl.items():
            t0 = time.perf_counter()
            c.control(x, u, r)
            wall[name].append(time.perf_counter() - t0)
            iters[name].append(c.diagnostics.iterations)
            not_opt[name] += c.diagnostics.status != "optimal"
        t = ctrl["structured"].diagnostics.times
        for key, v in zip(parts, (t["linearize"] + t["discretize"], t["stages"], t["solve"])):
            parts[key].append(v)
    n_opt = res.status[-len(states):].tolist().count("optimal")
    print(f"\nTs = {Ts * 1e3:g} ms, n_p = {n_p} ({n_p * Ts * 1e3:g} ms horizon): {len(states)} steps replayed from "
          f"an SLMPC loop ({n_opt} optimal in the loop); the whole step (linearize ... solve)")
    print(f"  {'formulation':<12} {'median':>8} {'p99':>8} {'max':>8} {'iters med/max':>14} {'p99<Ts':>7} "
          f"{'not opt':>8}   (ms)")
    for name in NAMES:
        v, it = np.array(wall[name]), np.array(iters[name])
        p99 = np.percentile(v, 99)
        print(f"  {name:<12} {np.median(v) * 1e3:8.3f} {p99 * 1e3:8.3f} {v.max() * 1e3:8.3f} "
              f"{np.median(it):7.0f}/{it.max():<6d} {str(bool(p99 < Ts)):>7} {not_opt[name]:>8}")
    for name, v in parts.items():
        print(f"  structured, {name:<22} median {np.median(v) * 1e3:.3f} ms")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="a smoke run: few states, short loops")
    ap.add_argument("--states", type=int, default=12, help="replayed states per horizon (Ts = 10 ms)")
    ap.add_argument("--repeats", type=int, default=2, help="timed solves per state")
    ap.add_argument("--blocks", type=int, default=10, help="move blocks of the blocked formulation")
    ap.add_argument("--rt-duration", type=float, default=1.4, help="length (s) of the Ts = 2 ms loop")
    args = ap.parse_args()
    if args.quick:
        args.states, args.repeats, args.rt_duration = 2, 1, 0.1
    m = VSAModel()
    with threadpool_limits(1):
        print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; BLAS 1 thread; "
              f"load average {os.getloadavg()}")
        ref, states, _ = loop_states(m, 0.01, 20, 2.0, 0.9)
        pick = np.linspace(0, len(states) - 1, args.states).astype(int)
        times, gaps = scan(m, ref, [states[i] for i in pick], args.repeats, args.blocks)
        print(f"\nTs = 10 ms: QP formation + solve (ms), median over {args.states} replayed states of the best of "
              f"{args.repeats}; blocked = {args.blocks} growing blocks; DAQP cold")
        print(f"  {'n_p':>5} {'dense':>10} {'structured':>11} {'blocked':>10}   {'|u0 hpipm-daqp|':>16} "
              f"{'|u0 blocked-dense| med/max':>27}")
        for n_p in HORIZONS:
            e, bm, bx, fails, n = gaps[n_p]
            print(f"  {n_p:5d} {times['dense'][n_p] * 1e3:10.3f} {times['structured'][n_p] * 1e3:11.3f} "
                  f"{times['blocked'][n_p] * 1e3:10.3f}   {e:16.1e} {bm:13.1e} / {bx:.1e}"
                  + (f"   ({fails}/{n} not optimal)" if fails else ""))
        print("  growth exponent (log-log slope, n_p = 20 ... 160): "
              + ", ".join(f"{name} {exponent(t):.2f}" for name, t in times.items()))
        real_time_case(m, 0.002, 100, args.rt_duration, args.blocks)
        print(f"\nload average (1, 5, 15 min) at the end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
