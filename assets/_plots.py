"""Small plots for the Dagster UI's asset metadata (markdown with an inline PNG); the report's
figures are drawn by `dashboards.figures` (a layer above this one)."""

from __future__ import annotations

import base64
import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import polars as pl

__all__ = ["lines_markdown"]


def lines_markdown(frame: pl.DataFrame, x: str, y: str, by: tuple[str, ...], title: str) -> str | None:
    """A markdown image of `y` against `x`, one line per `by` group (None for an empty frame)."""
    if frame.height == 0:
        return None
    fig, ax = plt.subplots(figsize=(5, 2.6))
    for key, part in frame.sort(x).group_by(list(by), maintain_order=True):
        ax.plot(
            part[x].to_numpy(), part[y].to_numpy(), label=" ".join(str(k).rsplit("/", 1)[-1] for k in key)
        )
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    if len(ax.get_lines()) <= 12:
        ax.legend(fontsize=6)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=60, bbox_inches="tight")
    plt.close(fig)
    return f"![{title}](data:image/png;base64,{base64.b64encode(buf.getvalue()).decode('ascii')})"
