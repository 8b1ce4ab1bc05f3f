"""The published results under ``docs/results/`` hold the files their READMEs name.

A results folder's README lists the files that let a reader redo its analysis (the runs'
results files under ``runs/``). A too-broad ``.gitignore`` pattern once kept every such
``runs/`` folder out of git while the READMEs said they were there.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results"
NAMED_RUNS_FILE = re.compile(r"`runs/([^`]+)`")
"""A results file named in a README: ```runs/<method>_seed_<s>.npz``` (a pattern) or a name."""


def _readmes() -> list[Path]:
    return sorted(RESULTS.glob("*/README.md"))


@pytest.mark.parametrize("readme", _readmes(), ids=lambda p: p.parent.name)
def test_a_results_readme_names_only_files_that_are_there(readme: Path) -> None:
    folder = readme.parent
    for name in NAMED_RUNS_FILE.findall(readme.read_text()):
        pattern = re.sub(r"<[^>]+>", "*", name)
        found = sorted((folder / "runs").glob(pattern))
        assert found, f"{readme.relative_to(RESULTS)} names runs/{name}, which is not there"


@pytest.mark.skipif(shutil.which("git") is None or not (RESULTS.parents[1] / ".git").exists(),
                    reason="needs a git checkout")  # fmt: skip
def test_git_does_not_ignore_files_under_docs() -> None:
    probes = [str(RESULTS / "auv" / "runs" / "cddqn_seed_0.npz"),
              str(RESULTS / "auv" / "logs" / "x.csv")]  # fmt: skip
    done = subprocess.run(["git", "check-ignore", *probes], cwd=RESULTS, capture_output=True,
                          text=True)  # fmt: skip
    assert done.returncode == 1, f"ignored by .gitignore: {done.stdout.split()}"
