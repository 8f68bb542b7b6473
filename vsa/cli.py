"""The command line ``vsa`` (``python -m vsa``): ``reproduce`` (the paper's comparison, its figures) and ``sweep``.

Book chapters: ``book/08_reproduction.ipynb`` (reproduce) and ``book/12_robustness.ipynb`` (sweep).

Exit codes: 0 success; 2 bad usage (one line naming the option, or the file and the key, or the
environment variable); 1 a failed run (one line; the traceback with ``--debug``); 128 + n when
stopped by signal n (SIGINT: 130). Every option and output path is checked before any work, and
an interrupted run leaves the earlier outputs as they were (:class:`vsa.io.StagedSet`).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import traceback
from pathlib import Path

from .core.checks import integer, positive
from .experiment import BACKENDS, CONTROLLERS, run_experiment, version_of
from .fast.cache import env_flag
from .io import OptionError, output_file
from .sweep import SweepFileError, load_sweep_file, run_sweep, write_results

PROG = "vsa"

#: The environment variables read as switches (checked before any work).
ENV_FLAGS = ("VSA_FAST", "VSA_NO_CACHE")


class UsageError(ValueError):
    """Bad usage: exit 2 with the message."""


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Each option's default in its help, unless the help states it."""

    def _get_help_string(self, action):
        return action.help if "(default:" in action.help else super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage block), each option's default in the help."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, formatter_class=_Help, **kwargs)

    def error(self, message: str):
        """Exit 2 with ``prog: error: message`` on one line."""
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (--help for the usage)\n")


def _typed(check):
    """An argparse ``type`` from a :mod:`vsa.core.checks` helper (the value parsed as a number first)."""
    def parse(text: str):
        try:
            return check(float(text) if check is positive else int(text), "value")
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{text!r}: {str(exc).removeprefix('value ')}") from None
    parse.__name__ = "number" if check is positive else "integer"
    return parse


def _controllers(text: str) -> list[str] | None:
    if text.strip().lower() == "all":
        return None
    names = [c.strip() for c in text.split(",")]
    bad = [c for c in names if c not in CONTROLLERS]
    if bad or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"{text!r}: give distinct names of {', '.join(CONTROLLERS)}, "
                                         "comma-separated, or 'all'")
    return names


def _parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="print the traceback of an error")
    parser = _Parser(prog=PROG, description=__doc__.splitlines()[0], parents=[common])
    parser.add_argument("--version", action="version", version=f"{PROG} {version_of('vsa-slmpc')}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    rep = sub.add_parser("reproduce", parents=[common], help="run the controllers on the paper's experiment")
    rep.add_argument("--controllers", type=_controllers, default="all", help="comma-separated names (slmpc, rti, "
                     "nmpc) or 'all'")
    rep.add_argument("--out", default="results", help="folder of the .npz files, results.json, table.md, "
                     "manifest.json")
    rep.add_argument("--figures", default=None, help="also write the figures (PNG, PDF) to this folder")
    rep.add_argument("--duration", type=_typed(positive), default=16.0, help="length of the reference (s)")
    rep.add_argument("--substeps", type=_typed(integer), default=2, help="RK4 steps of the plant per sample")
    rep.add_argument("--backend", choices=BACKENDS, default="auto", help="auto: compiled C when it builds, else "
                     "the core classes (the reason is recorded); compiled: compiled or fail")
    rep.add_argument("--rig", action="store_true", help="the emulated rig: encoder readings (RIG_ENCODERS counts), "
                     "the input delayed by the paper's computation time of each controller (1.25 ms SLMPC, 2.17 ms "
                     "NMPC), an EKF between the encoders and the controller, with delay compensation; the .npz "
                     "files then also hold the readings y_meas and the estimate x_est")
    rep.add_argument("--offset-free", action="store_true", help="with --rig: the EKF also estimates a link-torque "
                     "disturbance, which the controller predicts with (offset-free tracking)")
    sw = sub.add_parser("sweep", parents=[common], help="run a sweep described in a JSON/YAML file")
    sw.add_argument("config", help="sweep file (.json, .yaml): base, grid, monte_carlo, out, cache, n_jobs, "
                    "scheduler, max_runs (example: examples/sweep.yaml)")
    sw.add_argument("--out", default=None, help="CSV of the results (default: the file's out, else sweep.csv)")
    sw.add_argument("--n-jobs", type=int, default=None, help="worker processes, at most one per core and per run "
                    "(-1: one per core) (default: the file's n_jobs, else -1)")
    sw.add_argument("--scheduler", default=None, help="address of a Dask scheduler, tcp://host:8786 "
                    "(default: the file's scheduler, else local processes)")
    sw.add_argument("--max-runs", type=_typed(integer), default=None, help="allow a sweep of more runs than the "
                    "file's max_runs (default: the file's max_runs, else 10000)")
    return parser


def _reproduce(args: argparse.Namespace) -> int:
    try:
        doc = run_experiment(args.controllers, out=args.out, duration=args.duration, substeps=args.substeps,
                             figures=args.figures, rig=args.rig, offset_free=args.offset_free, backend=args.backend)
    except OptionError as exc:
        raise UsageError(f"--{exc.option.replace('_', '-')}: {exc}") from exc
    print(f"mode: {doc['mode']['text']}")
    for k, v in doc["controllers"].items():
        t, c = v["time_ms"], doc["provenance"]["controllers"][k]
        print(f"{v['label']:>14}: RMSE {v['rmse_deg']:.3f} deg, time mean {t['mean']:.3f} ms, median "
              f"{t['median']:.3f} ms, p95 {t['p95']:.3f} ms, max {t['max']:.3f} ms; backend {c['backend']}"
              + (f" ({c['fallback_reason']})" if c["fallback_reason"] else ""))
    print(f"wrote {Path(args.out) / 'manifest.json'} and its set" + (f", figures in {args.figures}" if args.figures
                                                                      else ""))
    return 0


def _sweep(args: argparse.Namespace) -> int:
    try:
        configs, opts = load_sweep_file(args.config, max_runs=args.max_runs)
        out = output_file(args.out or opts.get("out", "sweep.csv"), "--out" if args.out else f"{args.config}: out",
                          protect=(Path(args.config),))
    except (SweepFileError, OptionError) as exc:
        raise UsageError(str(exc)) from exc
    if args.n_jobs == 0:
        raise UsageError("--n-jobs: must be a non-zero number of workers (-1: one per core)")
    df = run_sweep(configs, cache=opts.get("cache", True), n_jobs=args.n_jobs or opts.get("n_jobs", -1),
                   scheduler=args.scheduler or opts.get("scheduler"))
    for note in df.attrs["notes"]:
        print(f"{PROG} sweep: warning: {note}", file=sys.stderr)
    write_results(df, out)
    print(f"{len(df)} runs ({int(df['cached'].sum()) if len(df) else 0} from the cache), "
          f"{int(df['failed'].sum()) if len(df) else 0} failed; wrote {out}")
    return 0


def _stop(signum: int, frame) -> None:
    raise SystemExit(128 + signum)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``vsa`` and ``python -m vsa``; returns the exit code (``argv`` default ``sys.argv[1:]``)."""
    args = _parser().parse_args(argv)          # bad syntax: argparse's one line and exit 2
    debug, prog = getattr(args, "debug", False), f"{PROG} {args.command}"
    old = {s: signal.signal(s, _stop) for s in (signal.SIGTERM, signal.SIGHUP)}   # finally blocks run
    try:
        for name in ENV_FLAGS:
            try:
                env_flag(name)
            except ValueError as exc:
                raise UsageError(str(exc)) from None
        if "VSA_BACKEND" in os.environ:        # read by earlier versions: say so rather than ignore it
            print(f"{prog}: warning: VSA_BACKEND is not read any more; choose with --backend", file=sys.stderr)
        return _reproduce(args) if args.command == "reproduce" else _sweep(args)
    except UsageError as exc:
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; no partial output written", file=sys.stderr)
        return 130
    except SystemExit as exc:
        if isinstance(exc.code, int) and exc.code > 128:
            print(f"{prog}: stopped by signal {exc.code - 128}; no partial output written", file=sys.stderr)
            return exc.code
        raise
    except Exception as exc:     # a failed run: one line, the traceback with --debug
        if debug:
            traceback.print_exc()
        text = " ".join(str(exc).split())
        print(f"{prog}: failed: {type(exc).__name__}{': ' + text if text else ''}"
              + ("" if debug else " (--debug for the traceback)"), file=sys.stderr)
        return 1
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
