"""One sample of each controller runs the modules the README names, in order, and no more code than that.

A profiler hook records which ``vsa`` modules' functions run during one ``control`` call; the
order in which the stage modules are first entered must be the README's chain, and the files a
default SLMPC sample executes must stay readable in one sitting (<= 2,500 lines in all).
"""
import re
import sys
from pathlib import Path

import numpy as np

import vsa
from vsa.core.model import VSAModel
from vsa.core.rti import RTI
from vsa.core.slmpc import SLMPC

README = Path(__file__).resolve().parents[1] / "README.md"
STAGES = ["core.linearize", "core.discretize", "core.prediction", "core.qp"]


def readme_chain(label: str) -> list[str]:
    m = re.search(rf"^{re.escape(label)}:\s*`([^`]+)`", README.read_text(), flags=re.M)
    assert m, f"README has no line '{label}: `... -> ...`'"
    return [s.strip() for s in m.group(1).split("→")]


def traced(call) -> tuple[list[str], set[str]]:
    """The ``vsa`` modules in the order their functions are first entered, and their files."""
    order, files = [], set()

    def hook(frame, event, arg):
        mod = frame.f_globals.get("__name__", "")
        if event == "call" and mod.startswith("vsa."):
            if Path(frame.f_code.co_filename).is_file():       # not the code dataclasses generate
                files.add(frame.f_code.co_filename)
            if mod not in order:
                order.append(mod)

    sys.setprofile(hook)
    try:
        call()
    finally:
        sys.setprofile(None)
    return [m.removeprefix("vsa.") for m in order], files


def test_slmpc_sample_runs_the_readme_chain_in_at_most_2500_lines():
    m = VSAModel()
    x0, u0 = m.initial_state()
    mpc = SLMPC(m)
    r = np.tile([-np.pi / 2 + 0.1, 0.0], (mpc.horizon, 1))
    mpc.control(x0, u0, r)
    order, files = traced(lambda: mpc.control(x0, u0, r))
    assert [s for s in order if s in STAGES] == readme_chain("SLMPC.control"), order
    files |= {vsa.__file__, sys.modules["vsa.core"].__file__}          # what a reader opens first
    lines = sum(len(Path(f).read_text().splitlines()) for f in files)
    assert lines <= 2500, (lines, sorted(files))


def test_rti_sample_runs_the_readme_chain():
    m = VSAModel()
    x0, u0 = m.initial_state()
    rti = RTI(m)
    r = np.tile([-np.pi / 2 + 0.1, 0.0], (rti.horizon, 1))
    rti.control(x0, u0, r)
    order, _ = traced(lambda: rti.control(x0, u0, r))
    assert [s for s in order if s in STAGES] == readme_chain("RTI.control"), order
