"""The paper's experiment (Sec. III-IV): every controller on the same plant and reference, compared.

Book chapter: ``book/08_reproduction.ipynb``. Command line: ``python -m vsa reproduce``.

Two modes: *ideal* (the controller gets the plant's exact state, its input acts at once) and the
*emulated rig* (``rig=True``; chapters ``book/11_emulation.ipynb``, ``book/11b_estimation.ipynb``):
encoder readings of :data:`vsa.lab.emulation.RIG_ENCODERS`, the input delayed by the paper's mean
computation time of each controller (:data:`PAPER_DELAYS`) and an extended Kalman filter between
the encoders and the controller, with delay compensation; ``offset_free=True`` adds its
link-torque disturbance state, which the controller predicts with.

Every output says how it was made (:func:`provenance`): the package and dependency versions, the
git commit, the machine, and per controller its class, backend, fallback reason and settings.
The files of a run are written as one set (:class:`vsa.io.StagedSet`: staged, renamed in
together, ``manifest.json`` last).
"""
from __future__ import annotations

import copy
import dataclasses
import functools
import json
import os
import platform
import subprocess
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from .core.checks import choice, flag, integer
from .core.model import VSAModel
from .core.nmpc import NMPC
from .core.rti import RTI
from .core.slmpc import SLMPC
from .io import OptionError, StagedSet, output_dir
from .lab.metrics import summarize
from .lab.reference import paper_reference
from .lab.simulate import SimResult, simulate

#: name -> (label, core class). :func:`make_controller` builds them with the paper's settings.
CONTROLLERS = {"slmpc": ("SLMPC", SLMPC), "rti": ("NMPC (RTI)", RTI), "nmpc": ("NMPC (IPOPT)", NMPC)}

#: ``backend`` of :func:`make_controller`: the compiled subclass if it builds, the core class
#: (``"numpy"`` says the same), or the compiled one without fallback.
BACKENDS = ("auto", "core", "numpy", "compiled")

#: The paper's numbers (Sec. IV), measured on the real robot.
PAPER_VALUES = {"slmpc": {"rmse_deg": 0.64, "time_ms_mean": 1.25},
                "nmpc": {"rmse_deg": 0.54, "time_ms_mean": 2.17},
                "machine": "Intel i5-4690, C (Eigen + qpOASES / ACADO)"}

#: Input delay of each controller on the emulated rig (s): the paper's mean computation times on
#: its rig (Sec. IV), fixed so that a run is reproducible.
PAPER_DELAYS = {"slmpc": 1e-3 * PAPER_VALUES["slmpc"]["time_ms_mean"],
                "rti": 1e-3 * PAPER_VALUES["nmpc"]["time_ms_mean"],
                "nmpc": 1e-3 * PAPER_VALUES["nmpc"]["time_ms_mean"]}

#: The paper's four claims (Sec. IV), in its words, keyed as in :func:`check_claims`.
PAPER_CLAIMS = {
    "a_rmse": "the RMSE of SLMPC (0.64°) is close to that of NMPC (0.54°)",
    "b_time": "SLMPC's average computation time (1.25 ms) is about half of NMPC's (2.17 ms)",
    "c_bounds": "the state and input bounds hold (NMPC exceeded the wheel-current bound twice on the rig)",
    "d_smoother": "SLMPC's inputs are smoother than NMPC's",
}

#: Sampling time of the experiment (s).
EXPERIMENT_TS = 0.01

#: The figures of :func:`write_figures` (each as ``.png`` and ``.pdf``).
FIGURE_NAMES = ("fig3", "fig4", "compressions", "timing", "tracking_error")

#: The dependencies whose versions :func:`provenance` records.
DEPENDENCIES = ("numpy", "scipy", "casadi", "daqp", "cvxpy", "sympy")


def make_controller(name: str, model, backend: str = "auto", **overrides):
    """Controller ``name`` of :data:`CONTROLLERS` with the paper's settings and ``overrides`` applied.

    ``backend="auto"`` builds :class:`vsa.fast.compiled.CompiledSLMPC` / ``CompiledRTI`` when they
    build, else the core class with ``fallback_reason`` saying why; ``"core"`` (or ``"numpy"``) the
    core class; ``"compiled"`` the compiled one or its :class:`~vsa.fast.compiled.CompileError`.
    The NMPC (IPOPT) has no compiled variant (``"auto"`` gives the core class).

    Examples
    --------
    >>> c = make_controller("slmpc", VSAModel(), backend="core", horizon=10)
    >>> c.horizon, c.backend, c.fallback_reason
    (10, 'numpy', '')
    """
    core = CONTROLLERS[choice(name, tuple(CONTROLLERS), "controller")][1]
    if choice(backend, BACKENDS, "backend") in ("core", "numpy") or (name == "nmpc" and backend == "auto"):
        return core(model, **overrides)
    if name == "nmpc":
        raise ValueError("backend='compiled': the NMPC (IPOPT) has no compiled variant")
    from .fast.compiled import CompiledRTI, CompiledSLMPC, CompileError

    fast = CompiledSLMPC if name == "slmpc" else CompiledRTI
    try:
        return fast(model, **overrides)
    except (CompileError, ValueError) as exc:      # ValueError: an option only the core class has
        if backend == "compiled":
            raise
        ctrl = core(model, **overrides)            # the same options' own error, if they are bad
        ctrl.fallback_reason = f"{fast.__name__}: {' '.join(str(exc).split())}"
        return ctrl


def rig_setup(name: str, model, Ts: float = EXPERIMENT_TS, offset_free: bool = False) -> dict:
    """The emulated rig of controller ``name``: keyword arguments of :func:`vsa.lab.simulate.simulate`.

    Encoders of :data:`~vsa.lab.emulation.RIG_ENCODERS`, the input delayed by :data:`PAPER_DELAYS`,
    an :class:`~vsa.lab.estimation.EKF` on the same encoder counts (with a link-torque disturbance
    when ``offset_free``) and delay compensation; a new estimator each call.

    Examples
    --------
    >>> kw = rig_setup("slmpc", VSAModel(), offset_free=True)
    >>> kw["emulation"].delay, kw["estimator"].disturbance_kind, kw["delay_compensation"]
    (0.00125, 'input', True)
    """
    from .lab.emulation import RIG_ENCODERS, Emulation
    from .lab.estimation import EKF

    return {"emulation": Emulation(counts_per_rev=RIG_ENCODERS, delay=PAPER_DELAYS[name]),
            "estimator": EKF(model, Ts, counts_per_rev=RIG_ENCODERS, disturbance="input" if offset_free else None),
            "delay_compensation": True}


def mode_of(rig: bool = False, offset_free: bool = False, controllers: Sequence[str] | None = None) -> dict:
    """The experiment's mode as stored in ``results.json`` (``mode``): name, switches, one sentence.

    Examples
    --------
    >>> mode_of()["name"], mode_of(rig=True, offset_free=True)["name"]
    ('ideal', 'rig+offset-free')
    """
    if not rig:
        return {"name": "ideal", "rig": False, "offset_free": False,
                "text": "ideal: the controller gets the plant's exact state, its input acts at once"}
    from .lab.emulation import RIG_ENCODERS

    names = list(CONTROLLERS) if controllers is None else list(controllers)
    delays = ", ".join(f"{CONTROLLERS[k][0]} {1e3 * PAPER_DELAYS[k]:g} ms" for k in names)
    counts = ", ".join(f"{k} {v}" for k, v in RIG_ENCODERS.items())
    return {"name": "rig+offset-free" if offset_free else "rig", "rig": True, "offset_free": bool(offset_free),
            "text": (f"emulated rig: encoder readings (counts per revolution: {counts}), the input delayed by "
                     f"the paper's computation time ({delays}), an EKF on the readings"
                     + (" with a link-torque disturbance state (offset-free tracking)" if offset_free else "")
                     + ", delay compensation"),
            "encoders": dict(RIG_ENCODERS), "delays_s": {k: PAPER_DELAYS[k] for k in names},
            "estimator": {"type": "EKF", "disturbance": "input" if offset_free else None,
                          "delay_compensation": True}}


def machine() -> dict:
    """This machine: ``cpu`` (model name), ``cores``, ``python`` (version)."""
    cpu = platform.processor() or platform.machine()
    try:
        cpu = next(line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                   if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version()}


def machine_name() -> str:
    """CPU model, core count and Python version of this machine, in one line (the table's)."""
    m = machine()
    return f"{m['cpu']}, {m['cores']} cores, Python {m['python']}"


def _git() -> dict | None:
    """``{"commit", "dirty"}`` of the checkout the package runs from, or None (not a git checkout)."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        run = functools.partial(subprocess.run, capture_output=True, text=True, timeout=30, check=True)
        commit = run(["git", "-C", str(root), "rev-parse", "HEAD"]).stdout.strip()
        dirty = run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"]).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": bool(dirty)}


def version_of(package: str) -> str | None:
    """The installed version of ``package`` (``"vsa-slmpc"``: this one), or None."""
    try:
        return version(package)
    except PackageNotFoundError:
        return None


@functools.cache
def _provenance() -> dict:
    return {"vsa": version_of("vsa-slmpc"), "versions": {p: version_of(p) for p in DEPENDENCIES}, "git": _git(),
            "machine": machine()}


def provenance() -> dict:
    """How this process computes: ``vsa`` (the installed version), ``versions`` of :data:`DEPENDENCIES`, ``git``
    (``commit``, ``dirty``; None outside a checkout) and ``machine`` (:func:`machine`); a fresh copy."""
    return copy.deepcopy(_provenance())


def controller_provenance(ctrl) -> dict:
    """``class``, ``backend``, ``fallback_reason`` and ``settings`` (a dict) of a controller."""
    return {"class": type(ctrl).__name__, "backend": ctrl.backend, "fallback_reason": ctrl.fallback_reason,
            "settings": json.loads(json.dumps(dataclasses.asdict(ctrl.settings), default=str))}


def check_claims(summaries: dict) -> dict:
    """Our numbers for each of the paper's four claims (:data:`PAPER_CLAIMS`), where the runs exist.

    No pass/fail criterion is invented: ``a_rmse`` (both RMSEs, their ratio, the paper's, which
    tracks better), ``b_time`` (SLMPC's mean time over each NMPC's, the paper's), ``c_bounds`` (per
    controller: inputs inside their bounds, the largest state violation), ``d_smoother`` (total
    variation per input, SLMPC over NMPC: below 1 is smoother). ``summaries``: name ->
    :func:`vsa.lab.metrics.summarize` of its run.
    """
    out: dict = {}
    s = summaries.get("slmpc")
    key = "nmpc" if "nmpc" in summaries else ("rti" if "rti" in summaries else None)
    nm = summaries.get(key) if key else None
    if s and nm:
        out["a_rmse"] = {"slmpc": s["rmse_deg"], "nmpc": nm["rmse_deg"], "nmpc_key": key,
                         "slmpc_over_nmpc": s["rmse_deg"] / nm["rmse_deg"],
                         "paper": {"slmpc": 0.64, "nmpc": 0.54, "slmpc_over_nmpc": 0.64 / 0.54},
                         "better": "slmpc" if s["rmse_deg"] < nm["rmse_deg"] else "nmpc"}
        times = {k: summaries[k]["time_ms"]["mean"] for k in ("rti", "nmpc") if k in summaries}
        out["b_time"] = {"slmpc_over": {k: s["time_ms"]["mean"] / v for k, v in times.items()},
                         "paper": 1.25 / 2.17}
        out["d_smoother"] = {"slmpc_over_nmpc": {k: v / nm["total_variation"][k]
                                                 for k, v in s["total_variation"].items()}, "nmpc_key": key}
    inputs = ("I1", "I2", "Iw")
    out["c_bounds"] = {k: {"inputs_inside": all(v["violation"].get(i, 0.0) == 0.0 for i in inputs),
                           "largest_state_violation": {n: x for n, x in v["violation"].items() if n not in inputs}}
                       for k, v in summaries.items()}
    return out


def claims_text(claims: dict) -> list[str]:
    """The paper's claims in its words, each followed by what these runs measured, as Markdown lines."""
    out = ["", "The paper's claims (its words), and what these runs measured:", ""]
    a, b, d = claims.get("a_rmse"), claims.get("b_time"), claims.get("d_smoother")
    if a:
        order = ("here SLMPC tracks better than NMPC, the reverse of the paper" if a["better"] == "slmpc"
                 else "here too NMPC tracks better")
        out.append(f"- (a) paper: {PAPER_CLAIMS['a_rmse']}. Here: SLMPC {a['slmpc']:.3f}°, "
                   f"{a['nmpc_key'].upper()} {a['nmpc']:.3f}° (ratio {a['slmpc_over_nmpc']:.2f}, paper "
                   f"{a['paper']['slmpc_over_nmpc']:.2f}); {order}.")
    if b:
        ratios = ", ".join(f"SLMPC/{k.upper()} = {v:.2f}" for k, v in b["slmpc_over"].items())
        out.append(f"- (b) paper: {PAPER_CLAIMS['b_time']} (ratio {b['paper']:.2f}). Here "
                   f"(mean times, this machine, Python): {ratios}.")
    c = claims.get("c_bounds", {})
    if c:
        worst = {k: max(v["largest_state_violation"].values(), default=0.0) for k, v in c.items()}
        out.append(f"- (c) paper: {PAPER_CLAIMS['c_bounds']}. Here: inputs inside their bounds at every sample "
                   "for " + ", ".join(f"{k} ({'yes' if v['inputs_inside'] else 'no'})" for k, v in c.items())
                   + "; largest state-constraint violation " + ", ".join(f"{k} {w:.2g}" for k, w in worst.items())
                   + " (units of the quantity; the linearization error of the prediction).")
    if d:
        r = ", ".join(f"{k} {v:.2f} ({'smoother' if v < 1 else 'rougher'})" for k, v in d["slmpc_over_nmpc"].items())
        out.append(f"- (d) paper: {PAPER_CLAIMS['d_smoother']}. Here, total variation SLMPC/"
                   f"{d['nmpc_key'].upper()} per current: {r}.")
    return out


def results_table(summaries: dict, machine: str, claims: dict | None = None, mode: dict | None = None,
                  controllers: dict | None = None) -> str:
    """Markdown table of the comparison, the paper's values beside ours; the claims and backends below.

    ``summaries``: name -> summary with its ``label``; ``machine``: :func:`machine_name`; ``claims``:
    :func:`check_claims`; ``mode``: :func:`mode_of`; ``controllers``: name -> :func:`controller_provenance`.
    """
    lines = [f"Machine: {machine} (paper: {PAPER_VALUES['machine']}; the paper's numbers are from the real "
             "robot, ours from simulation)", ""]
    if mode is not None:
        lines += [f"Mode: {mode['text']}.", ""]
    lines += ["| controller | RMSE (deg) | paper RMSE | time mean (ms) | median | p95 | max | paper mean "
              "| TV I1 / I2 / Iw (A) |", "|---|---|---|---|---|---|---|---|---|"]
    for k, v in summaries.items():
        paper, t, tv = PAPER_VALUES.get("nmpc" if k == "rti" else k, {}), v["time_ms"], v["total_variation"]
        lines.append(f"| {v['label']} | {v['rmse_deg']:.3f} | {paper.get('rmse_deg', '—')} | {t['mean']:.3f} "
                     f"| {t['median']:.3f} | {t['p95']:.3f} | {t['max']:.3f} | {paper.get('time_ms_mean', '—')} "
                     f"| {tv['I1']:.1f} / {tv['I2']:.1f} / {tv['Iw']:.1f} |")
    names = list(next(iter(summaries.values()))["violation"]) if summaries else []
    lines += ["", "Largest constraint violation (units of the quantity: rad/s, m, A):", "",
              "| controller | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    lines += [f"| {v['label']} | " + " | ".join(f"{v['violation'][n]:.3g}" for n in names) + " |"
              for v in summaries.values()]
    est = {k: v["estimate_rms"] for k, v in summaries.items() if "estimate_rms" in v}
    if est:
        states = list(next(iter(est.values())))
        lines += ["", "RMS error of the estimate the controller got (in the state's unit: rad, rad/s):", "",
                  "| controller | " + " | ".join(states) + " |", "|---|" + "---|" * len(states)]
        lines += [f"| {summaries[k]['label']} | " + " | ".join(f"{e[n]:.3g}" for n in states) + " |"
                  for k, e in est.items()]
    if controllers:
        lines += ["", "Backends: " + "; ".join(
            f"{summaries[k]['label']} {c['backend']} ({c['class']})"
            + (f", not compiled: {c['fallback_reason']}" if c["fallback_reason"] else "")
            for k, c in controllers.items()) + "."]
    if claims:
        lines += claims_text(claims)
    return "\n".join(lines) + "\n"


def write_figures(results: dict, model, out_dir: str | os.PathLike, Ts: float = EXPERIMENT_TS) -> list[Path]:
    """Figs. 3-4, compressions, timing and tracking error (:data:`FIGURE_NAMES`) as PNG and PDF in ``out_dir``.

    ``results``: controller name -> :class:`~vsa.lab.simulate.SimResult`. Each file is written
    atomically and byte-reproducibly; for a set written together use :func:`run_experiment`.
    """
    import matplotlib.pyplot as plt

    from .plotting import paper
    from .plotting.style import save_figure

    labelled = {CONTROLLERS[k][0] if k in CONTROLLERS else k: v for k, v in results.items()}
    labelled = {n: labelled[n] for n in sorted(labelled, key=lambda n: (not n.startswith("NMPC"), n))}
    makers = {"fig3": lambda: paper.fig3(labelled, model), "fig4": lambda: paper.fig4(labelled, model),
              "compressions": lambda: paper.fig_compressions(labelled, model),
              "timing": lambda: paper.fig_timing(labelled, Ts), "tracking_error": lambda: paper.fig_error(labelled)}
    paths = []
    for name in FIGURE_NAMES:
        fig = makers[name]()
        try:
            paths += save_figure(fig, Path(out_dir) / name)
        finally:
            plt.close(fig)
    return paths


def _estimate_rms(res: SimResult, model) -> dict:
    """RMS of the estimate's error (the state the controller got minus the plant's), per state."""
    return dict(zip(model.state_names, map(float, np.sqrt(np.mean((res.x_est - res.x) ** 2, axis=0)))))


def _checked(names, duration, substeps, warmup, progress, rig, offset_free, backend):
    """The options, checked; a bad one is a :class:`vsa.io.OptionError` naming it."""
    def check(option, fun, *args):
        try:
            return fun(*args)
        except ValueError as exc:
            raise OptionError(option, str(exc)) from None

    names = list(CONTROLLERS) if names is None else names
    if isinstance(names, str) or not names or len(set(names)) != len(names):
        raise OptionError("controllers", f"controllers must be a list of distinct names of {tuple(CONTROLLERS)}, "
                                         f"got {names!r}")
    for n in names:
        check("controllers", choice, n, tuple(CONTROLLERS), "controllers[i]")
    ref = check("duration", paper_reference, EXPERIMENT_TS, duration)
    check("substeps", integer, substeps, "substeps")
    check("warmup", integer, warmup, "warmup", 0)
    if progress is not None:
        check("progress", flag, progress, "progress")
    check("rig", flag, rig, "rig")
    check("backend", choice, backend, BACKENDS, "backend")
    if check("offset_free", flag, offset_free, "offset_free") and not rig:
        raise OptionError("offset_free", "offset_free needs rig=True (--rig): the rig's estimator estimates the "
                                         "disturbance")
    return list(names), ref


def run_experiment(controllers: Sequence[str] | None = None, out: str | os.PathLike = "results",
                   duration: float = 16.0, substeps: int = 2, warmup: int = 5,
                   figures: str | os.PathLike | None = None, progress: bool | None = None, rig: bool = False,
                   offset_free: bool = False, backend: str = "auto") -> dict:
    """Run the comparison; write ``out/<name>.npz``, ``results.json``, ``table.md`` (and the figures) as one set.

    Every option and both folders are checked before any work (a :class:`vsa.io.OptionError`
    naming the option); the files are staged in the target folders and renamed in together with
    ``out/manifest.json`` (their hashes and the provenance) last (:class:`vsa.io.StagedSet`), so
    nothing else in the folders is touched and an error or a kill leaves the earlier set.

    Parameters
    ----------
    controllers : sequence of str, optional
        Names of :data:`CONTROLLERS` (default all).
    out, figures : path-like
        Folder of the results; of the figures (None: none drawn).
    duration : float
        Length of the reference (s); 16 for the paper's experiment.
    substeps, warmup : int
        RK4 steps of the plant per sample; untimed controller calls before each run.
    progress : bool, optional
        A progress bar per run (default: when stderr is a terminal).
    rig, offset_free : bool
        The emulated rig (:func:`rig_setup`), with the estimator's disturbance state.
    backend : str
        Of :func:`make_controller` (one of :data:`BACKENDS`).

    Returns
    -------
    dict
        The content of ``results.json``.
    """
    names, ref = _checked(controllers, duration, substeps, warmup, progress, rig, offset_free, backend)
    dirs = {"out": output_dir(out, "out")}
    if figures is not None:
        dirs["figures"] = output_dir(figures, "figures")
    mode = mode_of(rig, offset_free, names)
    model = VSAModel()
    with StagedSet(dirs, dirs["out"] / "manifest.json") as staged:
        ctrls = {n: make_controller(n, model, backend) for n in names}      # a compile error: before the runs
        prov = provenance() | {"seeds": {"emulation": 0} if rig else {},
                               "controllers": {n: controller_provenance(c) for n, c in ctrls.items()}}
        results, summaries = {}, {}
        for n, ctrl in ctrls.items():
            res = simulate(ctrl, model, ref, substeps=substeps, warmup=warmup, progress=progress,
                           **(rig_setup(n, model, ref.Ts, offset_free) if rig else {}))
            res.meta.update(mode=mode["name"], provenance={k: v for k, v in prov.items() if k != "controllers"})
            res.save(staged.folder("out") / f"{n}.npz")
            results[n], summaries[n] = res, {"label": CONTROLLERS[n][0], **summarize(res, model)}
            if res.x_est is not None:
                summaries[n]["estimate_rms"] = _estimate_rms(res, model)
        doc = {"machine": machine_name(), "mode": mode, "paper": PAPER_VALUES,
               "reference": {"Ts": ref.Ts, "n": ref.n, "duration_s": float(ref.t[-1])},
               "plant": {"integrator": "RK4", "substeps": substeps, "blas_threads": 1},
               "controllers": summaries, "claims": check_claims(summaries), "provenance": prov}
        (staged.folder("out") / "results.json").write_text(json.dumps(doc, indent=2))
        (staged.folder("out") / "table.md").write_text(
            results_table(summaries, doc["machine"], doc["claims"], mode, prov["controllers"]))
        if figures is not None:
            write_figures(results, model, staged.folder("figures"), ref.Ts)
        staged.commit(prov, stale=[dirs["out"] / f"{n}.npz" for n in CONTROLLERS])
    return doc

