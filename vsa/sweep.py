"""Sweeps of closed-loop runs (grids, Monte Carlo samples) in parallel processes or on Dask, cached.

Book chapter: ``book/12_robustness.ipynb`` (``book/12a_sweep_machinery.ipynb``). Command line:
``python -m vsa sweep FILE`` (an example: ``examples/sweep.yaml``).

A *configuration* (:data:`DEFAULTS`) describes one closed-loop run; :func:`normalize_config` checks
it, :func:`run_config` runs it into a *row*: the configuration, the measures and how they were
computed (controller class, backend, fallback reason, settings, versions, commit, machine).
:func:`run_sweep` runs many with joblib (at most one worker per core and per run) or on Dask,
and keeps each successful row in the disk cache (:class:`vsa.fast.cache.Cache` ``"sweep"``, JSON)
under :func:`config_key`; a row read back is marked ``cached``. ``VSA_NO_CACHE=1``: no cache.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import math
import os
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from .core.checks import choice, flag, integer, nonnegative, positive, weights
from .core.model import VSAModel
from .core.params import VSAParams
from .experiment import BACKENDS, CONTROLLERS, make_controller, provenance
from .fast.cache import Cache, CacheError, env_flag
from .lab.emulation import RIG_ENCODERS, Emulation
from .lab.estimation import EKF, EKFSettings, quantization_variance
from .lab.metrics import summarize
from .lab.reference import paper_reference
from .lab.simulate import simulate

#: Defaults of a configuration (the paper's experiment with SLMPC).
DEFAULTS = {
    "controller": "slmpc",       # a name of vsa.experiment.CONTROLLERS
    "backend": "auto",           # of vsa.experiment.make_controller
    "formulation": "dense",      # SLMPC's QP: "dense", "blocked" (BLOCKS growing blocks) or "structured"
    "Ts": 0.01,                  # s
    "horizon": None,             # steps; None: round(horizon_time / Ts)
    "horizon_time": 0.2,         # s
    "duration": 16.0,            # s of the reference
    "substeps_per_10ms": 2,      # RK4 steps of the plant per 10 ms
    "perturb_seed": None,        # None: the nominal plant; else the seed of VSAParams.perturbed
    "perturb_rel": 0.2,          # relative half-width of the perturbation
    "emulation": None,           # None or fields of vsa.lab.emulation.Emulation (counts_per_rev "rig" allowed)
    "estimator": None,           # None or fields of vsa.lab.estimation.EKFSettings, and delay_compensation
    "Q": None,                   # None: the controller's weights
    "R": None,
}

FORMULATIONS = ("dense", "blocked", "structured")  # SLMPC's QPs: dense, move blocking, stage-wise (HPIPM)
BLOCKS = 10             # growing blocks of formulation="blocked" (at most the horizon)
MAX_RUNS = 10_000       # runs a sweep file may expand to without its own max_runs
FILE_KEYS = ("base", "grid", "monte_carlo", "out", "cache", "n_jobs", "scheduler", "max_runs")
_VERSION = "3"          # of the cached rows' format and meaning


class SweepFileError(ValueError):
    """A sweep file or configuration that cannot be used: one line naming the file (or ``config``) and the key."""


def _optional(check):
    return lambda v, name, *args: None if v is None else check(v, name, *args)


def _mapping(v, name: str, known: Iterable[str] | None = None) -> dict:
    """``v`` if it is a dict (of the keys ``known`` only); the messages leave the naming to the caller."""
    if not isinstance(v, dict):
        raise ValueError(f"must be a mapping or null, got {v!r}")
    unknown = sorted(set(v) - set(v if known is None else known))
    if unknown:
        raise ValueError(f"unknown key {unknown[0]!r}; known: {', '.join(known)}")
    return v


def _emulation(v, name: str) -> dict:
    """The emulation's fields, all of them (``"rig"`` counts written out)."""
    v = dict(_mapping(v, name, [f.name for f in dataclasses.fields(Emulation)]))
    if v.get("counts_per_rev") == "rig":
        v["counts_per_rev"] = dict(RIG_ENCODERS)
    return dataclasses.asdict(Emulation(**v))


def _estimator(v, name: str) -> dict:
    """The estimator's fields as given (sorted), with ``delay_compensation`` (default True)."""
    fields = [f.name for f in dataclasses.fields(EKFSettings) if f.name != "counts_per_rev"]
    v = {"delay_compensation": True, **_mapping(v, name, [*fields, "disturbance_matrix", "delay_compensation"])}
    flag(v["delay_compensation"], f"{name}.delay_compensation")
    if v.get("disturbance_matrix") is not None and np.ndim(v["disturbance_matrix"]) != 2:
        raise ValueError(f"{name}.disturbance_matrix must be a list of rows, got {v['disturbance_matrix']!r}")
    EKFSettings(**_ekf_fields(v))                 # its own checks, naming the field
    return dict(sorted(v.items()))


def _ekf_fields(est: dict) -> dict:
    """The :class:`~vsa.lab.estimation.EKFSettings` fields of a configuration's estimator (lists as tuples)."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in est.items()
            if k not in ("delay_compensation", "disturbance_matrix")}


def _text(v, name: str) -> str:
    if not isinstance(v, str) or not v.strip():
        raise ValueError(f"{name} must be a non-empty string, got {v!r}")
    return v


def _fraction(v, name: str) -> float:
    if nonnegative(v, name) < 1:
        return float(v)
    raise ValueError(f"{name} must be < 1, got {v!r}")


def _jobs(v, name: str) -> int:
    if integer(v, name, -2**31) == 0:
        raise ValueError(f"{name} must be a non-zero number of workers (< 0: one per core), got 0")
    return v


#: The run options of a sweep file and their checks.
_OPTIONS = {"out": _text, "cache": flag, "n_jobs": _jobs, "scheduler": _optional(_text), "max_runs": integer}

_CHECKS = {
    "controller": lambda v, n: choice(v, tuple(CONTROLLERS), n),
    "backend": lambda v, n: choice(v, BACKENDS, n),
    "formulation": lambda v, n: choice(v, FORMULATIONS, n),
    "Ts": lambda v, n: positive(v, n, "s"),
    "horizon": _optional(lambda v, n: integer(v, n, 2)),
    "horizon_time": lambda v, n: positive(v, n, "s"),
    "duration": lambda v, n: positive(v, n, "s"),
    "substeps_per_10ms": integer,
    "perturb_seed": _optional(lambda v, n: integer(v, n, 0)),
    "perturb_rel": _fraction,
    "emulation": _optional(_emulation),
    "estimator": _optional(_estimator),
    "Q": _optional(lambda v, n: list(weights(v, 2, n, strict=False))),
    "R": _optional(lambda v, n: list(weights(v, 3, n, strict=True))),
}


def normalize_config(config: dict, where: str = "config", names: dict | None = None) -> dict:
    """The full configuration (every key of :data:`DEFAULTS`), checked, in canonical types (``horizon`` resolved).

    A bad value is a :class:`SweepFileError` naming ``where`` and the key (``names``: a key's place in
    a file, e.g. ``"grid.Ts"``).

    Examples
    --------
    >>> normalize_config({"Ts": 0.02})["horizon"]
    10
    """
    names = names or {}

    def bad(key: str, msg: str) -> SweepFileError:
        return SweepFileError(f"{where}: {names.get(key, key)}: {' '.join(msg.split())}")

    if not isinstance(config, dict):
        raise SweepFileError(f"{where}: a configuration must be a mapping, got {config!r}")
    unknown = sorted(set(config) - set(DEFAULTS))
    if unknown:
        raise bad(unknown[0], f"unknown key; known: {', '.join(DEFAULTS)}")
    cfg = {**DEFAULTS, **config}
    for key, check in _CHECKS.items():
        try:
            cfg[key] = check(cfg[key], key)
        except (TypeError, ValueError) as exc:
            raise bad(key, str(exc)) from None
    if cfg["formulation"] != "dense" and cfg["controller"] != "slmpc":
        raise bad("formulation", f"{cfg['formulation']!r} is a QP of SLMPC only, not of {cfg['controller']!r}")
    if cfg["controller"] == "nmpc" and cfg["backend"] == "compiled":
        raise bad("backend", "the NMPC (IPOPT) has no compiled variant")
    if cfg["horizon"] is None:
        cfg["horizon"] = int(round(cfg["horizon_time"] / cfg["Ts"]))
        if cfg["horizon"] < 2:
            raise bad("horizon_time", f"{cfg['horizon_time']:g} s at Ts = {cfg['Ts']:g} s is a horizon of "
                                      f"{cfg['horizon']} steps; at least 2 are needed")
    if cfg["duration"] < cfg["Ts"]:
        raise bad("duration", f"{cfg['duration']:g} s is shorter than one sample (Ts = {cfg['Ts']:g} s)")
    return cfg


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 (16 hex digits) of the package's source files but the figures': a row is valid for that code only."""
    h = hashlib.sha256()
    root = Path(__file__).parent
    for p in sorted(q for q in root.rglob("*.py") if "plotting" not in q.parts):
        h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes())
    return h.hexdigest()[:16]


def config_key(config: dict) -> str:
    """The cache key of a run: its normalized configuration, the code (:func:`code_fingerprint`), the versions, the CPU.

    Equivalent configurations share it (``horizon: None`` and the horizon it stands for, an unused ``perturb_rel``).

    Examples
    --------
    >>> config_key({}) == config_key({"horizon": 20}) != config_key({"horizon": 21})
    True
    """
    view = normalize_config(config)
    view.pop("horizon_time")                      # folded into horizon
    if view["perturb_seed"] is None:
        view.pop("perturb_rel")                   # unused on the nominal plant
    env = provenance()
    text = json.dumps({"v": _VERSION, "code": code_fingerprint(), "vsa": env["vsa"], "versions": env["versions"],
                       "machine": env["machine"], **view}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def _controller(cfg: dict, model):
    over = {"Ts": cfg["Ts"], "horizon": cfg["horizon"]} | {k: tuple(cfg[k]) for k in ("Q", "R") if cfg[k]}
    if cfg["formulation"] == "structured":
        from .fast.structured import StructuredSLMPC
        return StructuredSLMPC(model, **over)
    if cfg["formulation"] == "blocked":
        over["blocks"] = min(BLOCKS, cfg["horizon"])
    return make_controller(cfg["controller"], model, cfg["backend"], **over)


def _ekf(est: dict, emu, model, Ts: float):
    """The EKF of a configuration for its emulation's readings (counts, noise); without noise, an encoder
    read exactly gets the variance of one count of :data:`~vsa.lab.emulation.RIG_ENCODERS`."""
    counts = emu.counts_per_rev if emu is not None else None
    noise = emu.noise_std if emu is not None else 0.0
    if noise == 0.0:
        noise = tuple(0.0 if e.name in (counts or {}) else float(np.sqrt(quantization_variance(RIG_ENCODERS[e.name])))
                      for e in model.encoders)
    return EKF(model, Ts, disturbance_matrix=est.get("disturbance_matrix"),
               **{"counts_per_rev": counts, "noise_std": noise, **_ekf_fields(est)})


def run_config(config: dict) -> dict:
    """Run the closed loop of one configuration (:data:`DEFAULTS`) and return its row.

    The row: the configuration (mappings as JSON), ``rmse_deg``, ``time_ms_*`` (mean, median, p95,
    p99, max), ``violation_<name>``, ``tv_<input>``, ``frac_relaxed``, ``rt_fraction`` (worst time
    over Ts), ``failed``, ``error``, with an estimator ``est_rms_<state>``, and the provenance:
    ``controller_class``, ``backend_used``, ``fallback_reason``, ``settings`` (JSON), versions, commit,
    machine. A bad configuration is a :class:`SweepFileError`; a failed run a row with ``failed``.
    """
    cfg = normalize_config(config)
    row = {k: json.dumps(v, sort_keys=True) if isinstance(v, (dict, list)) else v for k, v in cfg.items()}
    env, git = provenance(), provenance()["git"] or {}
    row |= {"vsa_version": env["vsa"], "git_commit": git.get("commit"), "git_dirty": git.get("dirty"),
            "machine": f"{env['machine']['cpu']}, {env['machine']['cores']} cores", "python": env["machine"]["python"],
            **{f"version_{k}": v for k, v in env["versions"].items()}}
    Ts = cfg["Ts"]
    try:
        model = plant = VSAModel()
        if cfg["perturb_seed"] is not None:
            plant = VSAModel(VSAParams().perturbed(np.random.default_rng(cfg["perturb_seed"]), cfg["perturb_rel"]))
        ctrl = _controller(cfg, model)
        row |= {"controller_class": type(ctrl).__name__, "backend_used": ctrl.backend,
                "fallback_reason": ctrl.fallback_reason,
                "settings": json.dumps(dataclasses.asdict(ctrl.settings), sort_keys=True, default=str)}
        emu = Emulation(**cfg["emulation"]) if cfg["emulation"] else None
        est = cfg["estimator"]
        res = simulate(ctrl, plant, paper_reference(Ts, cfg["duration"]),
                       substeps=max(1, round(cfg["substeps_per_10ms"] * Ts / 0.01)), warmup=3, progress=False,
                       emulation=emu, estimator=None if est is None else _ekf(est, emu, model, Ts),
                       delay_compensation=bool(est and est["delay_compensation"]))
        s = summarize(res, plant)
        row |= {"rmse_deg": s["rmse_deg"], "failed": not math.isfinite(s["rmse_deg"]),
                "error": "" if math.isfinite(s["rmse_deg"]) else "non-finite RMSE",
                "frac_relaxed": float(np.mean(res.status != "optimal")),
                "rt_fraction": float(np.max(res.compute_time) / Ts)}
        row |= {f"{p}_{k}": v for p, d in (("time_ms", s["time_ms"]), ("violation", s["violation"]),
                                         ("tv", s["total_variation"])) for k, v in d.items()}
        if res.x_est is not None:
            rms = np.sqrt(np.mean((res.x_est - res.x) ** 2, axis=0))
            row |= {f"est_rms_{n}": float(v) for n, v in zip(model.state_names, rms)}
    except Exception as exc:      # a failed run is data, not a crash of the sweep
        row |= {"failed": True, "error": f"{type(exc).__name__}: {' '.join(str(exc).split())}",
                "rmse_deg": float("nan")}
    return row


def workers(n_jobs: int, n_tasks: int) -> int:
    """Worker processes for ``n_tasks`` runs: ``n_jobs`` (< 0: one per core), at most one per core and per run."""
    cores = os.cpu_count() or 1
    return max(1, min(cores if n_jobs < 0 else n_jobs, n_tasks, cores))


def _rows(configs: list[dict], n_jobs: int, scheduler: str | None, progress: bool):
    """The rows of ``configs`` in order, as they are computed."""
    import joblib

    tasks = (joblib.delayed(run_config)(c) for c in configs)
    if scheduler is not None:
        from dask.distributed import Client
        with Client(scheduler), joblib.parallel_config(backend="dask"):
            yield from joblib.Parallel(return_as="generator")(tasks)
        return
    n = workers(n_jobs, len(configs))
    from tqdm.auto import tqdm
    if n == 1:
        yield from (tqdm if progress else iter)(run_config(c) for c in configs)
        return
    try:
        with joblib.parallel_config(backend="loky", inner_max_num_threads=1):
            gen = joblib.Parallel(n_jobs=n, return_as="generator")(tasks)
            yield from (tqdm(gen, total=len(configs), desc="sweep") if progress else gen)
    finally:                                     # joblib's workers would idle for minutes
        from joblib.externals.loky import reusable_executor
        if reusable_executor._executor is not None:
            reusable_executor._executor.shutdown(wait=True, kill_workers=True)


def run_sweep(configs: Sequence[dict], cache: bool = True, n_jobs: int = -1, scheduler: str | None = None,
              progress: bool | None = None):
    """Run the configurations (all checked first): a ``pandas.DataFrame``, one row each, in their order.

    ``cache``: read and keep rows in the disk cache (a row read back has ``cached`` True; a cache
    that cannot be used is a note in ``attrs["notes"]``); ``n_jobs``: worker processes, non-zero
    (< 0: one per core; never more than cores or runs); ``scheduler``: a Dask scheduler's address
    (``tcp://host:8786``); ``progress``: a progress bar (default: when stderr is a terminal).
    """
    import pandas as pd

    if isinstance(configs, dict):
        raise ValueError("configs must be a sequence of configurations, got one dict")
    cfgs = [normalize_config(c, f"configs[{i}]") for i, c in enumerate(configs)]
    _jobs(n_jobs, "n_jobs")
    store, notes = None, []
    if flag(cache, "cache") and not env_flag("VSA_NO_CACHE"):
        try:
            store = Cache("sweep")
        except CacheError as exc:
            notes.append(f"the sweep cache is not used: {exc}")
    rows, todo = [None] * len(cfgs), {}         # todo: key -> the indices of its configurations
    for i, key in enumerate(map(config_key, cfgs)):
        hit = store.get(key) if store is not None else None
        if hit is None:
            todo.setdefault(key, []).append(i)
        else:
            rows[i] = {**json.loads(hit.read_bytes()), "cached": True}
    progress = sys.stderr.isatty() if progress is None else progress
    for key, row in zip(todo, _rows([cfgs[v[0]] for v in todo.values()], n_jobs, scheduler, progress)):
        if store is not None and not row["failed"]:
            try:
                store.put(key, json.dumps(row).encode())
            except OSError as exc:
                notes.append(f"a row was not cached: {exc}")
        for i in todo[key]:
            rows[i] = {**row, "cached": False}
    df = pd.DataFrame(rows, columns=None if rows else [*DEFAULTS, "rmse_deg", "failed", "error", "cached"])
    df.attrs["notes"] = notes
    return df


def grid(base: dict | None = None, **axes: Sequence) -> list[dict]:
    """All combinations of the ``axes`` values (each a non-empty list) on top of ``base``.

    Examples
    --------
    >>> [c["Ts"] for c in grid({"controller": "slmpc"}, Ts=[0.005, 0.01])]
    [0.005, 0.01]
    """
    for k, v in axes.items():
        if not isinstance(v, (list, tuple)) or not v:
            raise ValueError(f"{k} must be a non-empty list of values, got {v!r}")
    return [{**(base or {}), **dict(zip(axes, values))} for values in itertools.product(*axes.values())]


def monte_carlo(base: dict | None = None, n: int = 100, seed: int = 0) -> list[dict]:
    """``n`` perturbed-plant configurations with seeds drawn from ``seed``; an emulation gets the same seed."""
    seeds = np.random.default_rng(integer(seed, "seed", 0)).integers(0, 2**31 - 1, size=integer(n, "n"))
    out = []
    for s in map(int, seeds):
        c = {**(base or {}), "perturb_seed": s}
        if c.get("emulation"):
            c["emulation"] = {**c["emulation"], "seed": s}
        out.append(c)
    return out


def _read(path: Path) -> dict:
    name, suffix = str(path), path.suffix.lower()
    if suffix not in (".json", ".yaml", ".yml"):
        raise SweepFileError(f"{name}: unknown file type {suffix or '(none)'!r}; sweep files are JSON or YAML")
    try:
        text = path.read_text()
        import yaml
        doc = (json.loads(text) if text.strip() else None) if suffix == ".json" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepFileError(f"{name}: cannot be read: {getattr(exc, 'strerror', None) or exc}") from None
    except Exception as exc:                      # json.JSONDecodeError, yaml.YAMLError
        raise SweepFileError(f"{name}: not valid {'JSON' if suffix == '.json' else 'YAML'}: "
                             f"{' '.join(str(exc).split())}") from None
    if not isinstance(doc, dict) or not doc:
        raise SweepFileError(f"{name}: must hold a mapping of the keys {', '.join(FILE_KEYS)}, got {doc!r:.60}")
    return doc


def load_sweep_file(path: str | os.PathLike, max_runs: int | None = None) -> tuple[list[dict], dict]:
    """The normalized configurations of a sweep file (JSON or YAML) and the run options it gives.

    Keys: ``base`` (a configuration), ``grid`` (``{key: [values]}``), ``monte_carlo`` (``{n, seed}``)
    and the run options ``out`` (CSV), ``cache`` (bool), ``n_jobs``, ``scheduler``, ``max_runs``
    (default :data:`MAX_RUNS`, overridden by the argument ``max_runs``, the command line's
    ``--max-runs``). Anything wrong is a :class:`SweepFileError` naming the file and the key.
    """
    name, doc = str(path), _read(Path(path))

    def check(key, fun, *args):
        try:
            return fun(*args)
        except (TypeError, ValueError) as exc:
            raise SweepFileError(f"{name}: {key}: {' '.join(str(exc).split())}") from None

    unknown = sorted(set(doc) - set(FILE_KEYS))
    if unknown:
        raise SweepFileError(f"{name}: {unknown[0]}: unknown key; known: {', '.join(FILE_KEYS)}")
    base, axes, mc = (check(k, _optional(_mapping), doc.get(k), k, known) or {}     # base, grid: normalize_config
                      for k, known in (("base", None), ("grid", None), ("monte_carlo", ("n", "seed"))))
    opts = {k: check(k, fun, doc[k], k) for k, fun in _OPTIONS.items() if k in doc}
    for k, v in axes.items():
        if not isinstance(v, list) or not v:
            raise SweepFileError(f"{name}: grid.{k}: must be a non-empty list of values, got {v!r}")
    n_mc = check("monte_carlo.n", integer, mc.get("n", 100), "n") if doc.get("monte_carlo") is not None else 1
    limit = opts.get("max_runs", MAX_RUNS) if max_runs is None else check("--max-runs", integer, max_runs, "max_runs")
    if (n := math.prod(map(len, axes.values())) * n_mc) > limit:
        raise SweepFileError(f"{name}: {'grid' if axes else 'monte_carlo'}: expands to {n} runs, more than max_runs = "
                             f"{limit}; set max_runs in the file (or --max-runs) to run that many")
    configs = grid(base, **axes)
    if doc.get("monte_carlo") is not None:
        configs = [c for b in configs for c in check("monte_carlo", monte_carlo, b, n_mc, mc.get("seed", 0))]
    where = {k: f"grid.{k}" if k in axes else f"base.{k}" for k in {*DEFAULTS, *base, *axes}}
    return [normalize_config(c, name, where) for c in configs], opts


def write_results(df, out: Path) -> Path:
    """The table as CSV at ``out``, through a temporary file beside it (a reader sees the old or the new file)."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(df.to_csv(index=False))
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out
