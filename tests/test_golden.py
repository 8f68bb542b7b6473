"""The reproduced numbers of ``make figures`` pinned: RMSE, constraint violations, smoothness, claims.

The golden values (``tests/golden/paper_experiment.json``) are the outputs of the code before the
lean-core redesign; the controllers here are the taught ones (numpy stages, CasADi's virtual
machine), which equal the compiled ones to rounding (``tests/test_compiled.py``).
"""
import json
from pathlib import Path

import numpy as np
import pytest

from vsa.core.model import VSAModel
from vsa.core.nmpc import NMPC
from vsa.core.rti import RTI
from vsa.core.slmpc import SLMPC
from vsa.lab.metrics import summarize
from vsa.lab.reference import paper_reference
from vsa.lab.simulate import simulate

GOLDEN = json.loads((Path(__file__).parent / "golden" / "paper_experiment.json").read_text())


@pytest.fixture(scope="module")
def summaries():
    model, ref = VSAModel(), paper_reference()
    cache = {}

    def run(name):
        if name not in cache:
            ctl = {"slmpc": SLMPC, "rti": RTI, "nmpc": NMPC}[name](model)
            cache[name] = summarize(simulate(ctl, model, ref), model)
        return cache[name]
    return run


def check(got: dict, want: dict) -> None:
    assert got["rmse_deg"] == pytest.approx(want["rmse_deg"], rel=1e-9)
    assert got["status_counts"] == want["status_counts"]
    for k, v in want["violation"].items():
        assert got["violation"][k] == pytest.approx(v, rel=1e-6, abs=1e-10), k
    for k, v in want["total_variation"].items():
        assert got["total_variation"][k] == pytest.approx(v, rel=1e-8), k


@pytest.mark.parametrize("name", ["slmpc", "rti"])
def test_paper_experiment_numbers(summaries, name):
    check(summaries(name), GOLDEN["controllers"][name])


@pytest.mark.slow
def test_paper_experiment_numbers_of_the_converged_nmpc_and_the_claims(summaries):
    check(summaries("nmpc"), GOLDEN["controllers"]["nmpc"])
    s, n = summaries("slmpc"), summaries("nmpc")
    assert s["rmse_deg"] / n["rmse_deg"] == pytest.approx(GOLDEN["claims"]["slmpc_over_nmpc_rmse"], rel=1e-9)
    for k, v in GOLDEN["claims"]["slmpc_over_nmpc_total_variation"].items():
        assert s["total_variation"][k] / n["total_variation"][k] == pytest.approx(v, rel=1e-8)
    assert np.all([c == {"optimal": 1601} for c in (s["status_counts"], n["status_counts"])])
