"""Figures of the paper (Fig. 5, 6, 7) and of the co-simulation checks, written as PNG/GIF files."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_fig5"]


def plot_fig5(result: dict, path: Path) -> Path:
    """Fig. 5: force against maximum deformation, model curve with the paper's points."""
    rows = result["rows"]
    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    ax.plot([r["model_mm"] for r in rows], [r["force_N"] for r in rows], "-", lw=2,
            label=f"softroll (n = {result['exponent']:.2f})")
    ax.plot([r["paper_mm"] for r in rows], [r["force_N"] for r in rows], "o", mfc="none", label="paper, Table I")
    ax.set_xlabel("maximum deformation at the centre of contact [mm]")
    ax.set_ylabel("force [N]")
    ax.set_title(f"Fig. 5: disc R = {result['parameters']['radius_m']*1e3:.0f} mm on the layer")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
