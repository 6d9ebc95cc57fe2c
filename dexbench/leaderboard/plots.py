"""The leaderboard's figures (matplotlib, Agg backend): per suite, a per-task success heatmap
(tasks × entries) and the per-episode distributions of the suite's error metrics per entry.

`write_plots` returns None (and writes nothing) when matplotlib is not installed; the tables do
not need it. PNGs are saved as 256-colour palette images (Pillow, a matplotlib dependency): a
third of the size, and without metadata, so that a rebuild of the same submissions gives the
same bytes.
"""

from __future__ import annotations

import importlib.util
import io
import math
from collections.abc import Sequence
from pathlib import Path

from dexbench.evaluation.summary import finite_values
from dexbench.leaderboard.render import SuiteBoard

#: Per-episode metrics whose distributions are drawn (where finite), with their axis labels.
DISTRIBUTION_METRICS = (("E_o_cm", "E_o (cm)"), ("E_h_cm", "E_h (cm)"), ("SR_o", "SR_o"),
                        ("SR_h", "SR_h"))


def available() -> bool:
    """Whether matplotlib can be imported."""
    return importlib.util.find_spec("matplotlib") is not None


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    Image.open(buf).convert("RGB").quantize(256).save(path, optimize=True)
    return path


def _label(entry) -> str:
    """The entry's name as literal text (a ``$`` would start matplotlib mathtext)."""
    return entry.name.replace("$", r"\$") + (" [privileged]" if entry.privileged else "")


def heatmap(board: SuiteBoard, path: Path) -> Path:
    """Per-task success (rows: the suite's tasks, columns: entries in rank order)."""
    import matplotlib.pyplot as plt
    import numpy as np

    entries = [s for _, s in board.entries]
    tasks = list(entries[0].tasks)
    grid = np.array([[s.summary["tasks"][t]["success"] for s in entries] for t in tasks],
                    dtype=float)
    fig, ax = plt.subplots(figsize=(3.2 + 1.1 * len(entries), 1.4 + 0.15 * len(tasks)))
    image = ax.imshow(np.ma.masked_invalid(grid), aspect="auto", cmap="viridis", vmin=0, vmax=1,
                      interpolation="nearest")
    ax.set_xticks(range(len(entries)), [_label(s) for s in entries], rotation=30, ha="right",
                  fontsize=8)
    ax.set_yticks(range(len(tasks)), [t.split("/", 1)[-1] for t in tasks], fontsize=6)
    ax.set_title(f"{board.name} v{board.version}: success per task", fontsize=10)
    fig.colorbar(image, ax=ax, fraction=0.04, pad=0.02, label="success")
    fig.tight_layout()
    return _save(fig, path)


def distributions(board: SuiteBoard, path: Path) -> Path | None:
    """Box plots of the per-episode metrics per entry (None when no metric has values)."""
    import matplotlib.pyplot as plt

    entries = [s for _, s in board.entries]
    series = []
    for key, label in DISTRIBUTION_METRICS:
        values = [finite_values([e["metrics"].get(key) for e in s.episodes]).tolist()
                  for s in entries]
        if any(values):
            series.append((label, values))
    if not series:
        return None
    fig, axes = plt.subplots(1, len(series), figsize=(1.2 + (1.0 + 0.7 * len(entries)) * len(series),
                                                      3.6), squeeze=False)
    for ax, (label, values) in zip(axes[0], series, strict=True):
        ax.boxplot([v or [math.nan] for v in values], widths=0.6, flierprops={"markersize": 3})
        ax.set_xticks(range(1, len(entries) + 1), [_label(s) for s in entries], rotation=30,
                      ha="right", fontsize=8)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"{board.name} v{board.version}: per-episode metric distributions", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def write_plots(boards: Sequence[SuiteBoard], out_dir: Path) -> dict[str, list[Path]] | None:
    """Every suite's figures in ``out_dir`` (``<suite>-success.png``, ``<suite>-metrics.png``),
    by suite name; None when matplotlib is absent."""
    if not available():
        return None
    import matplotlib

    matplotlib.use("Agg")
    out_dir.mkdir(parents=True, exist_ok=True)
    written: dict[str, list[Path]] = {}
    for board in boards:
        if not board.entries:
            continue
        paths = [heatmap(board, out_dir / f"{board.slug}-success.png"),
                 distributions(board, out_dir / f"{board.slug}-metrics.png")]
        written[board.name] = [p for p in paths if p is not None]
    return written
