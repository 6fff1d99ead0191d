"""What every figure of the command line shares."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # matplotlib is imported only by the commands that plot
    from matplotlib.figure import Figure


def save_figure(fig: Figure, path: Path, dpi: int = 120) -> Path:
    """Lay out ``fig``, write it to ``path`` (creating its folder) and release it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
