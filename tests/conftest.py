"""Fixtures shared by several test modules."""

from __future__ import annotations

from pathlib import Path

import pytest
from kneesim.experiments.provenance import README_BEGIN, README_END

from kneesim import cli


@pytest.fixture(scope="session")
def quick_all(tmp_path_factory) -> tuple[Path, Path]:
    """``kneesim experiment all --quick`` (seed 0, one trial, default initial impedance, both tuner
    presets) into a temporary docs/ folder, with a README whose results block it rewrites.

    Returns (docs folder, README path); the reports are under ``docs/results/<preset>/<experiment>``.
    """
    docs = tmp_path_factory.mktemp("docs")
    readme = docs / "README.md"
    readme.write_text(f"# x\n\nbefore\n\n{README_BEGIN}\nold figures\n{README_END}\n\nafter\n")
    assert cli.main(["experiment", "all", "--quick", "--trials", "1", "--initial", "default",
                     "--out", str(docs / "results"), "--readme", str(readme)]) == 0
    return docs, readme
