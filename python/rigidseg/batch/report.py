"""``rigidseg batch --report DIR``: the index as a table, and ``DIR/report.html``, a small
self-contained page (sortable table, histograms of the cluster counts and of the
quality, a link to each sequence's viewer)."""
from __future__ import annotations

import html
import logging
import math
from importlib import resources
from pathlib import Path
from typing import List, Optional, Sequence, Tuple, Union

from ..atomic import atomic_file
from .index import read_index
from .layout import Layout
from .progress import BatchProgress, ProgressLike

log = logging.getLogger("rigidseg.batch")

# column, header, kind (text | int | float | pct)
_TABLE = [("name", "name", "text"), ("status", "status", "text"), ("frames", "frames", "int"),
          ("vertices", "vertices", "int"), ("sequence", "kind", "text"), ("mode", "mode", "text"),
          ("clusters_min", "K min", "int"), ("clusters_median", "K median", "float"),
          ("clusters_max", "K max", "int"), ("fae_mean", "FAE %", "pct"), ("vae", "VAE %", "pct"),
          ("ari", "ARI", "float"), ("erms", "ERMS", "float"), ("seconds", "s", "float"),
          ("peak_memory_mb", "MB", "float"), ("error", "error", "text")]


def _missing(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value)) or str(value) in ("<NA>", "nan")


def _cell(value, kind: str) -> str:
    if _missing(value):
        return "-"
    if kind == "int":
        return str(int(value))
    if kind == "pct":
        return f"{100 * float(value):.1f}"
    if kind == "float":
        return f"{float(value):.3g}" if abs(float(value)) < 1000 else f"{float(value):.0f}"
    return str(value)


def format_table(frame, error_width: int = 60) -> str:
    """The index as a plain-text table, with a line of counts under it."""
    rows = [[h for _, h, _ in _TABLE]]
    for rec in frame.to_dict("records"):
        cells = [_cell(rec[c], k) for c, _, k in _TABLE]
        if len(cells[-1]) > error_width:
            cells[-1] = cells[-1][:error_width - 3] + "..."
        rows.append(cells)
    widths = [max(len(r[i]) for r in rows) for i in range(len(_TABLE))]
    lines = ["  ".join(c.ljust(w) if k == "text" else c.rjust(w) for c, w, (_, _, k) in zip(r, widths, _TABLE)).rstrip()
             for r in rows]
    lines.insert(1, "-" * len(lines[0]))
    return "\n".join(lines + ["", _counts(frame)])


def _counts(frame) -> str:
    counts = frame["status"].value_counts()
    parts = [f"{int(counts[s])} {s}" for s in ("done", "skipped", "failed", "pending") if s in counts]
    return f"{len(frame)} sequences: " + ", ".join(parts)


def histogram_svg(values: Sequence[float], title: str, bins: int = 10, width: int = 320, height: int = 160) -> str:
    """An SVG histogram (one ``<rect class="bar">`` per non-empty bin) with its title."""
    values = [float(v) for v in values]
    lo, hi = min(values), max(values)
    if hi - lo < 1e-12:
        edges = [lo - 0.5, lo + 0.5]
    else:
        edges = [lo + (hi - lo) * i / bins for i in range(bins + 1)]
    counts = [0] * (len(edges) - 1)
    for v in values:
        i = min(int((v - edges[0]) / (edges[-1] - edges[0]) * len(counts)), len(counts) - 1)
        counts[i] += 1
    top, left, bottom = max(counts), 28, height - 22
    bar_w = (width - left - 8) / len(counts)
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" role="img">']
    for i, c in enumerate(counts):
        if c:
            h = (bottom - 8) * c / top
            parts.append(f'<rect class="bar" x="{left + i * bar_w + 1:.1f}" y="{bottom - h:.1f}" '
                         f'width="{bar_w - 2:.1f}" height="{h:.1f}" fill="#4a7fb5">'
                         f'<title>{edges[i]:.3g} to {edges[i + 1]:.3g}: {c}</title></rect>')
    parts.append(f'<line x1="{left}" y1="{bottom}" x2="{width - 8}" y2="{bottom}" stroke="#888"/>')
    parts.append(f'<text x="{left}" y="{height - 6}" font-size="11">{edges[0]:.3g}</text>')
    parts.append(f'<text x="{width - 8}" y="{height - 6}" font-size="11" text-anchor="end">{edges[-1]:.3g}</text>')
    parts.append(f'<text x="4" y="14" font-size="11">{top}</text></svg>')
    return f"<figure>{''.join(parts)}<figcaption>{html.escape(title)} ({len(values)} sequences)</figcaption></figure>"


def _numbers(frame, column: str, scale: float = 1.0) -> List[float]:
    ok = frame["status"].isin(["done", "skipped"])
    return [scale * float(v) for v in frame.loc[ok, column] if not _missing(v)]


def build_report(frame, layout: Layout, title: str) -> str:
    """The HTML page of an index (links to the viewers that exist in the batch folder)."""
    plots = []
    for column, caption, scale in (("clusters_median", "clusters per frame (median)", 1.0),
                                   ("fae_mean", "FAE against the truth (mean, %)", 100.0),
                                   ("erms", "ERMS (global mode)", 1.0)):
        values = _numbers(frame, column, scale)
        if values:
            plots.append(histogram_svg(values, caption))
    head = "".join(f'<th class="{"text" if k == "text" else ""}">{html.escape(h)}</th>' for _, h, k in _TABLE)
    rows = []
    for rec in frame.to_dict("records"):
        cells = []
        for column, _, kind in _TABLE:
            value = rec[column]
            text = html.escape(_cell(value, kind))
            data = "" if _missing(value) else html.escape(str(value), quote=True)
            if column == "name" and (layout.result(str(value)) / "view.html").is_file():
                text = f'<a href="{html.escape(str(value), quote=True)}/view.html">{text}</a>'
            css = "error" if column == "error" else ("text" if kind == "text" else "")
            cells.append(f'<td class="{css}" data-v="{data}">{text}</td>')
        rows.append(f'<tr class="{html.escape(str(rec["status"]))}">{"".join(cells)}</tr>')
    template = resources.files(__package__).joinpath("report.html").read_text(encoding="utf-8")
    return (template.replace("__TITLE__", html.escape(title)).replace("__SUMMARY__", html.escape(_counts(frame)))
            .replace("__HISTOGRAMS__", "".join(plots)).replace("__HEAD__", head).replace("__ROWS__", "\n".join(rows)))


def write_views(frame, layout: Layout, progress: ProgressLike = None) -> int:
    """Write ``NAME/view.html`` for each finished sequence that has none; returns how many
    were written (a sequence whose input cannot be read is left without one)."""
    from ..errors import InputError
    from ..io import sequence_for_result
    from ..segmentation import Segmentation
    from ..viz.view import write_view

    todo = [rec for rec in frame.to_dict("records") if rec["status"] in ("done", "skipped")
            and not (layout.result(rec["name"]) / "view.html").is_file()]
    bar = BatchProgress(len(todo), progress)
    written = 0
    for rec in todo:
        folder = layout.result(rec["name"])
        try:
            seg = Segmentation.load(folder)
            truth = None if _missing(rec["truth"]) else rec["truth"]
            write_view(seg, sequence_for_result(seg), folder / "view.html", truth=truth)
            written += 1
        except InputError as exc:
            log.warning("%s: no viewer (%s)", rec["name"], exc)
        bar.add("done")
    return written


def write_report(out: Union[str, Path], views: bool = True, progress: ProgressLike = None,
                 title: Optional[str] = None) -> Tuple[str, Path]:
    """Print-ready table of the batch folder ``out`` and the path of its ``report.html``.

    Parameters
    ----------
    out : path
        A folder written by ``rigidseg batch``.
    views : bool
        First write the viewers (``NAME/view.html``) that are missing, so that every
        finished sequence is linked.
    progress : None, bool or callable
        The progress bar over the viewers written.
    title : str, optional
    """
    layout = Layout(Path(out))
    frame = read_index(out)
    if views:
        write_views(frame, layout, progress)
    page = build_report(frame, layout, title or f"rigidseg batch: {Path(out).resolve().name}")
    with atomic_file(layout.report_html, "w") as fh:
        fh.write(page)
    return format_table(frame), layout.report_html
