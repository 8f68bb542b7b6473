"""The README's measured table is generated from a complete results set (tools/readme_results.py)."""
from __future__ import annotations

import hashlib
import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("readme_results", ROOT / "tools" / "readme_results.py")
readme_results = importlib.util.module_from_spec(spec)
spec.loader.exec_module(readme_results)

DOC = {"machine": "test machine", "mode": {"name": "ideal"},
       "paper": {"slmpc": {"rmse_deg": 0.64, "time_ms_mean": 1.25}, "nmpc": {"rmse_deg": 0.54, "time_ms_mean": 2.17}},
       "reference": {"Ts": 0.01, "n": 1601},
       "controllers": {"slmpc": {"rmse_deg": 0.80912, "time_ms": {"median": 0.1, "mean": 0.2, "p95": 0.3}},
                       "rti": {"rmse_deg": 0.8341, "time_ms": {"median": 1.0, "mean": 1.1, "p95": 1.5}}},
       "provenance": {"git": {"commit": "0123456789abcdef", "dirty": True},
                      "controllers": {"slmpc": {"backend": "compiled", "fallback_reason": ""},
                                      "rti": {"backend": "casadi-vm", "fallback_reason": "no C compiler"}}}}


def _results(folder: Path, doc: dict = DOC) -> Path:
    """results.json and the manifest.json that lists it, as ``make figures`` writes them."""
    res = folder / "results.json"
    res.write_text(json.dumps(doc))
    digest = hashlib.sha256(res.read_bytes()).hexdigest()
    (folder / "manifest.json").write_text(json.dumps({"files": {"results.json": {"sha256": digest}}}))
    return res


def test_the_block_is_written_from_the_results_and_checked(tmp_path):
    res = _results(tmp_path)
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{readme_results.BEGIN}\nold\n{readme_results.END}\n\nrest\n")
    args = ["--results", str(res), "--readme", str(readme)]
    assert readme_results.main(args + ["--check"]) == 1        # stale block
    assert readme_results.main(args) == 0
    text = readme.read_text()
    assert "| SLMPC (DAQP) | 0.809 | 0.100 / 0.200 / 0.300 | 0.64°, 1.25 ms mean |" in text
    assert "| NMPC, real-time iteration (DAQP) | 0.834 | 1.000 / 1.100 / 1.500 | 0.54°, 2.17 ms mean |" in text
    assert "commit 0123456789 + changes; test machine" in text
    assert "NMPC, real-time iteration (DAQP) casadi-vm (not compiled: no C compiler)" in text
    assert text.startswith("# x\n\n") and text.endswith(f"{readme_results.END}\n\nrest\n")   # only the block
    assert readme_results.main(args + ["--check"]) == 0


def test_missing_or_unvouched_results_are_one_line(tmp_path, capsys):
    assert readme_results.main(["--results", str(tmp_path / "none.json")]) == 2
    assert "make figures" in capsys.readouterr().err
    res = _results(tmp_path)
    res.write_text(json.dumps({**DOC, "machine": "another run"}))           # not the set's results.json
    (tmp_path / "README.md").write_text(f"{readme_results.BEGIN}\n{readme_results.END}\n")
    assert readme_results.main(["--results", str(res), "--readme", str(tmp_path / "README.md")]) == 2
    assert "hash differs" in capsys.readouterr().err
    (tmp_path / "manifest.json").unlink()
    assert readme_results.main(["--results", str(res), "--readme", str(tmp_path / "README.md")]) == 2
    assert "does not list it" in capsys.readouterr().err


def test_the_install_facts_agree():
    """requires-python, the console script, LICENSE and CITATION.cff say what the package is."""
    import re
    import tomllib

    import yaml

    import vsa

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["requires-python"] == ">=3.11" and project["scripts"] == {"vsa": "vsa.cli:main"}
    assert project["license"] == {"text": "MIT"} and (ROOT / "LICENSE").read_text().startswith("MIT License")
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["license"] == "MIT"
    assert project["dynamic"] == ["version"]                           # read from vsa.__version__
    assert cff["version"] == vsa.__version__
    doi = re.search(r"zhakatayev2017slmpc.*?doi\s*=\s*\{([^}]+)\}", (ROOT / "book" / "references.bib").read_text(),
                    re.S).group(1)
    assert [r["doi"] for r in cff["references"]] == [doi]
