"""The benchmarks of ``make benchmark`` still run (a smoke run each, ``--quick``); they print, never assert times."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(p.name for p in BENCH.glob("bench_*.py")))
def test_benchmark_smoke_run(script, tmp_path):
    env = {**os.environ, "VSA_CACHE_DIR": os.environ.get("VSA_CACHE_DIR", str(tmp_path))}
    out = subprocess.run([sys.executable, str(BENCH / script), "--quick"], capture_output=True, text=True,
                         env=env, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "ms" in out.stdout or "us" in out.stdout
