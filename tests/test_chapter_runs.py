"""sweeps/chapter-runs.sh makes ahead the runs the notebooks train (`make book`, `make test`). Its
list may hold only registered experiments, and must hold every experiment a notebook names in a
cell that calls reproduce: one left out would still be made, but by its notebook, one run at a time."""

import re
import subprocess
from pathlib import Path

import nbformat

from cnaplib import experiments

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "sweeps" / "chapter-runs.sh"


def listed() -> list[str]:
    match = re.search(r"^EXPERIMENTS=\(([^)]*)\)", SCRIPT.read_text(), re.MULTILINE)
    return match.group(1).split()


def named_by_notebooks() -> set[str]:
    names = set()
    for path in sorted(ROOT.glob("notebooks/*.ipynb")) + sorted(ROOT.glob("book/*.ipynb")):
        for cell in nbformat.read(path, as_version=4).cells:
            if cell.cell_type == "code" and "reproduce(" in cell.source:
                names |= {n for n in re.findall(r"[\"']([\w.\-]+)[\"']", cell.source) if n in experiments.EXPERIMENTS}
    return names


def test_the_list_holds_registered_experiments_once_and_every_one_a_notebook_reproduces():
    names = listed()
    assert len(names) == len(set(names))
    assert sorted(set(names) - set(experiments.EXPERIMENTS)) == []
    assert {"table-4.2.1", "table-4.3", "figure-4.4.3"} <= named_by_notebooks()  # the scan finds names
    assert sorted(named_by_notebooks() - set(names)) == []


def test_a_bad_process_count_is_refused_naming_it():
    out = subprocess.run(["bash", str(SCRIPT), "0"], capture_output=True, text=True)
    assert out.returncode == 2
    assert "N must be a whole number >= 1, got '0'" in out.stderr
