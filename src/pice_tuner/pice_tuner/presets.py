"""The tuner's packaged presets, by name.

A module of its own, importing only :mod:`pathlib`, so that the command line can offer the
preset names without importing the tuner (:mod:`pice_tuner.config` loads the solvers, scipy
and osqp: about 2 s of ``kneesim --help``). :mod:`pice_tuner.config` loads them.
"""

from __future__ import annotations

from pathlib import Path

CONFIG_DIR = Path(__file__).parent / "config"
# seed: the seed's method with its stated parameters (the default); calibrated: the project's
# changes, each justified in its file by a measurement.
PRESETS = {"seed": CONFIG_DIR / "tuner.yaml", "calibrated": CONFIG_DIR / "tuner-calibrated.yaml"}
DEFAULT_PRESET = "seed"
