"""Write the README's "Measured here" table from ``results/results.json`` (of ``make figures``).

Run: ``make readme`` (after ``make figures``), or ``.venv/bin/python tools/readme_results.py
[--results results/results.json] [--readme README.md] [--check]``. The table sits between the
markers ``<!-- results:begin -->`` and ``<!-- results:end -->`` (nothing else of the README is
touched); it names the run it shows (date of results.json, commit, machine, mode, reference), so
the README never carries numbers typed by hand. ``results.json`` is used only if the set's
``manifest.json`` vouches for it (a complete run, not an interrupted one). ``--check`` exits 1 if
the README's block differs from what the results give.
"""
from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import sys
from pathlib import Path

BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
LABEL = {"slmpc": "SLMPC (DAQP)", "rti": "NMPC, real-time iteration (DAQP)", "nmpc": "NMPC, converged (IPOPT)"}


def table(doc: dict, stamp: str) -> str:
    """The Markdown block for the results document ``doc`` (the content of results.json)."""
    paper, ref, prov = doc.get("paper", {}), doc.get("reference", {}), doc.get("provenance", {})
    git = prov.get("git") or {}
    commit = f"commit {git['commit'][:10]}{' + changes' if git.get('dirty') else ''}; " if git.get("commit") else ""
    mode = (doc.get("mode") or {}).get("name", "ideal")
    lines = [f"From `make figures` ({stamp}; {commit}{doc.get('machine', '?')}; mode: {mode}; "
             f"{ref.get('n', '?')} samples, Ts = {ref.get('Ts', '?')} s):",
             "", "| controller | RMSE (deg) | time per step, median / mean / p95 (ms) | paper (real robot) |",
             "|---|---|---|---|"]
    for key, s in doc.get("controllers", {}).items():
        t, p = s["time_ms"], paper.get("nmpc" if key == "rti" else key, {})
        ptxt = f"{p['rmse_deg']}°, {p['time_ms_mean']} ms mean" if p else "—"
        lines.append(f"| {LABEL.get(key, key)} | {s['rmse_deg']:.3f} | {t['median']:.3f} / {t['mean']:.3f} / "
                     f"{t['p95']:.3f} | {ptxt} |")
    backends = prov.get("controllers", {})
    if backends:
        lines += ["", "Backends: " + "; ".join(f"{LABEL.get(k, k)} {c['backend']}"
                                               + (f" (not compiled: {c['fallback_reason']})" if c["fallback_reason"]
                                                  else "") for k, c in backends.items()) + "."]
    return "\n".join(lines)


def _vouched(res: Path) -> str | None:
    """Why ``res`` is not part of a complete set, or None."""
    try:
        entry = json.loads((res.parent / "manifest.json").read_text())["files"][res.name]
    except (OSError, ValueError, KeyError):
        return f"{res.parent / 'manifest.json'} does not list it (an interrupted or older run?)"
    return None if hashlib.sha256(res.read_bytes()).hexdigest() == entry["sha256"] else "its manifest's hash differs"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--results", default="results/results.json", help="results.json of make figures")
    ap.add_argument("--readme", default="README.md", help="the README to update")
    ap.add_argument("--check", action="store_true", help="only compare: exit 1 if the block is stale")
    a = ap.parse_args(argv)
    res, readme = Path(a.results), Path(a.readme)
    if not res.is_file():
        print(f"readme_results: {res} not found; run `make figures` first", file=sys.stderr)
        return 2
    problem = _vouched(res)
    if problem:
        print(f"readme_results: {res}: {problem}; run `make figures` again", file=sys.stderr)
        return 2
    text = readme.read_text()
    if BEGIN not in text or END not in text:
        print(f"readme_results: {readme} has no {BEGIN} ... {END} block", file=sys.stderr)
        return 2
    stamp = dt.datetime.fromtimestamp(res.stat().st_mtime, dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    head, rest = text.split(BEGIN, 1)
    old, tail = rest.split(END, 1)
    block = "\n" + table(json.loads(res.read_text()), stamp) + "\n"
    if a.check:           # the date aside (the first line's stamp), the block must be what the results give
        return 0 if old.split(";", 1)[-1] == block.split(";", 1)[-1] else 1
    readme.write_text(head + BEGIN + block + END + tail)
    return 0


if __name__ == "__main__":
    sys.exit(main())
