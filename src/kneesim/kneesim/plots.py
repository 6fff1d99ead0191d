"""What every figure of kneesim shares: pyplot, loaded once and only by the code that plots.

matplotlib (about 0.3 s and a backend choice) is imported here and nowhere else, by
:func:`pyplot`, so that the modules that also plot (walk, tuning, the experiment reports, the
bag plots) cost nothing extra to the closed loops, the nodes and the benchmarks that import them
without plotting.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from types import ModuleType

    from matplotlib.figure import Figure


def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the file-only Agg backend (no display needed)."""
    import matplotlib  # deferred on purpose: see the module docstring

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Figure, path: Path, dpi: int = 120) -> Path:
    """Lay out ``fig``, write it to ``path`` (creating its folder) and release it."""
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path
