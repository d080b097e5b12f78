"""The finished runs carried in docs/runs (docs/runs/README.md): present in a clone, readable, and the
figures the README gives for them."""

import re
from pathlib import Path

import pytest
import yaml

from ragstereo.analysis.report import load_results

RUNS = Path(__file__).resolve().parents[2] / "docs" / "runs"
# a row names its folder's seeds (seed0-2, seed0-1 or seed0 alone) and each seed's FAE, in px or a detector's AP points
ROWS = [(folder, [fae for fae in faes if fae])
        for folder, faes in ((m[0], m[1:]) for m in re.findall(
            r"^\| `([^`]+)/seed0(?:-[12])?` \| .*?\(FAE ([\d.]+)(?: / ([\d.]+))?(?: / ([\d.]+))? (?:px|AP points)",
            (RUNS / "README.md").read_text(), flags=re.M))]


def test_the_readme_lists_every_archived_folder():
    listed = {folder for folder, *_ in ROWS}
    present = {str(p.parent.parent.relative_to(RUNS)) for p in RUNS.glob("**/seed0/results.json")}
    assert listed and listed == present


@pytest.mark.parametrize("row", ROWS, ids=[row[0] for row in ROWS])
def test_an_archived_run_reads_and_holds_the_readmes_figures(row):
    folder, faes = row
    assert sorted(p.name for p in (RUNS / folder).glob("seed*")) == [f"seed{k}" for k in range(len(faes))]
    for seed, fae in enumerate(faes):
        run = RUNS / folder / f"seed{seed}"
        results = load_results(run)
        assert results.seed == seed and f"{results.fae.epe:.3f}" == fae
        config = yaml.safe_load((run / "config.yaml").read_text())
        assert config["init"]["weights"]["base"].startswith("weights-")
