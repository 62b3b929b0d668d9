"""Box plots of the time to find, in the shape of the paper's figures: groups along x, one box per series.

The paper's Fig. 3 groups by reward option and target with a box per team size, Fig. 4 by target with a box
per strategy, in two panels (scenario one above scenario two); a campaign's plots group by reward option with a
box per strategy. One drawing serves them all: a figure is a column of :class:`Panel`, a panel a list of
:class:`Box`, each box the times to find of the runs that found the target, with "found / completed" above it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sitl_harness.campaign import ResultRow

__all__ = ["Box", "Panel", "draw_panels"]

_DPI = 120


@dataclass(frozen=True)
class Box:
    """One box: where it stands and what it holds.

    Attributes
    ----------
    group : str
        The x-axis group (its tick label).
    series : str
        The box's series within the group (its colour and legend entry).
    times : tuple of float
        The times to find, s, of the runs that found the target.
    completed : int
        The completed runs (status ``ok``) the times were taken from.
    """

    group: str
    series: str
    times: tuple[float, ...]
    completed: int

    @classmethod
    def from_rows(cls, group: str, series: str, rows: Iterable[ResultRow]) -> Box:
        """The box of some runs: their completed ones, and the times of those that found the target.

        Parameters
        ----------
        group, series : str
            Where the box stands.
        rows : iterable of ResultRow
            The runs (any status: only the completed ones count, invalid and failed runs never).

        Returns
        -------
        Box
        """
        completed = [r for r in rows if r.status == "ok"]
        times = tuple(r.time_to_find_s for r in completed if r.found and r.time_to_find_s is not None)
        return cls(group, series, times, len(completed))


@dataclass(frozen=True)
class Panel:
    """One axes of a figure: its title and its boxes (groups and series in the order they first appear)."""

    title: str
    boxes: tuple[Box, ...]


def _ordered(values: Iterable[str]) -> list[str]:
    return list(dict.fromkeys(values))


def draw_panels(panels: Sequence[Panel], path: Path, t_max_s: float | None = None,
                colours: Mapping[str, str] | None = None) -> Path:
    """Draw a column of panels of box plots to an image file.

    Parameters
    ----------
    panels : sequence of Panel
        Top to bottom.
    path : Path
        The image (PNG).
    t_max_s : float, optional
        The mission time limit, drawn as a dashed line.
    colours : mapping of str to str, optional
        Colour per series; a series without one takes matplotlib's cycle colour of its index.

    Returns
    -------
    Path
        ``path``.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    colours = colours or {}
    widest = max(len(_ordered(b.group for b in p.boxes)) * len(_ordered(b.series for b in p.boxes)) for p in panels)
    fig = Figure(figsize=(1.6 + 1.1 * widest, 4.2 * len(panels)), layout="constrained")
    FigureCanvasAgg(fig)
    for index, panel in enumerate(panels):
        ax = fig.add_subplot(len(panels), 1, index + 1)
        groups = _ordered(b.group for b in panel.boxes)
        series = _ordered(b.series for b in panel.boxes)
        colour = {s: colours.get(s, f"C{i}") for i, s in enumerate(series)}
        width = 0.8 / len(series)
        for box in panel.boxes:
            x = groups.index(box.group) + (series.index(box.series) - (len(series) - 1) / 2) * width
            if box.times:
                drawn = ax.boxplot(box.times, positions=[x], widths=width * 0.85, patch_artist=True,
                                   medianprops={"color": "black"})
                drawn["boxes"][0].set_facecolor(colour[box.series])
            ax.annotate(f"{len(box.times)}/{box.completed}", (x, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(0, 2), textcoords="offset points", ha="center", va="bottom", fontsize=8)
        if t_max_s is not None:
            ax.axhline(t_max_s, color="gray", linestyle="--", linewidth=0.8)
        ax.set_xticks(range(len(groups)), groups)
        ax.set_xlim(-0.6, len(groups) - 0.4)
        ax.set_ylim(bottom=0)
        ax.set_ylabel("time to find the target (s)")
        ax.set_title(f"{panel.title} (found/completed above each box)", fontsize=9, pad=14)
        ax.legend(handles=[Patch(facecolor=colour[s], label=s) for s in series], loc="best", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    fig.savefig(path, dpi=_DPI)
    return path
