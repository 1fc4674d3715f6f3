"""How the report draws: the colour-blind-safe palette with markers for more series, line styles (matplotlib and
Plotly), the deviation floor of log axes, figure text that any font draws, and how a value is written in a label
or a table cell.

This module imports nothing of the harness: ``harness.crossval`` takes its palette from here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Okabe & Ito's colour-blind-safe palette (Color Universal Design), black last.
OKABE_ITO = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000")
#: Line styles told apart in print and by colour-blind readers: one per engine, engine pair or controller.
ENGINE_LINESTYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 3)), (0, (8, 2)))
#: The names of ENGINE_LINESTYLES, for captions.
LINESTYLE_NAMES = ("solid", "dashed", "dotted", "dash-dot", "dash-dot-dot", "sparse dots", "long dashes")
#: Plotly's dash names, one per engine in the interactive view.
PLOTLY_DASHES = ("solid", "dash", "dot", "dashdot", "longdashdot", "longdash")
#: Deviations are drawn down to this floor (rad): identical runs would otherwise vanish from a log axis.
DEVIATION_FLOOR = 1e-17


def format_value(value: Any) -> str:
    """A parameter for a label or a table cell: numbers to 3 significant digits, lists and nested lists (per-joint
    and matrix gains) element by element, anything else as text."""
    if isinstance(value, bool) or value is None:
        return str(value)
    if isinstance(value, (int, float, np.integer, np.floating)):
        value = float(value)
        if math.isnan(value):
            return "-"
        return f"{value:.3g}"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}={format_value(v)}" for k, v in value.items()) + "}"
    return str(value)


#: Markers that tell apart the series sharing a colour once the eight colours are used up (the first eight series
#: have none): series k gets colour k mod 8 and marker k // 8.
SERIES_MARKERS = ("", "o", "s", "^", "D", "v", "P", "X")
#: Variants (controller and parameters) drawn per figure: every one up to this many, else this many evenly spaced
#: in the sweep's order (the first and the last included; see :func:`drawn_variants`). Twelve lines are the most
#: that eight colours and two marker sets keep apart; the sweep figure shows every case.
MAX_VARIANTS_DRAWN = 12


def _palette(count: int) -> list[Any]:
    """``count`` colours: Okabe-Ito, repeated every eight (a repeat is told apart by its marker,
    :func:`series_marker`). Qualitative on purpose: evenly spaced shades of one colour map cannot be told apart
    beyond a handful."""
    return [OKABE_ITO[i % len(OKABE_ITO)] for i in range(count)]


def series_marker(index: int) -> str:
    """The marker of series ``index`` ("" for the first eight, then one per further cycle of the palette)."""
    return SERIES_MARKERS[(index // len(OKABE_ITO)) % len(SERIES_MARKERS)]


def drawn_variants(variants: list[str], limit: int = MAX_VARIANTS_DRAWN) -> list[str]:
    """The variants a figure draws: all of them up to ``limit``, else ``limit`` of them evenly spaced over the
    given order (indices round(k (n - 1) / (limit - 1)), so the first and the last are always drawn)."""
    if len(variants) <= limit:
        return list(variants)
    picks = sorted({round(k * (len(variants) - 1) / (limit - 1)) for k in range(limit)})
    return [variants[i] for i in picks]


def significant(value: Any, digits: int) -> str:
    """A number for a table cell to ``digits`` significant digits ("-" for NaN, text unchanged)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return format_value(value)
    value = float(value)
    if math.isnan(value):
        return "-"
    return f"{value:.{digits}g}"


_GLYPHS: frozenset[int] | None = None


def _font_glyphs() -> frozenset[int]:
    """The code points the figures' fonts can draw (matplotlib's default sans-serif family with its fallbacks)."""
    global _GLYPHS
    if _GLYPHS is None:
        from matplotlib import font_manager
        from matplotlib.ft2font import FT2Font

        props = font_manager.FontProperties()
        try:  # the fonts matplotlib falls back through, in order (matplotlib >= 3.6)
            paths = font_manager.fontManager._find_fonts_by_props(props)
        except Exception:
            paths = [font_manager.findfont(props)]
        glyphs: set[int] = set()
        for path in paths:
            try:
                glyphs.update(FT2Font(str(path)).get_charmap())
            except (OSError, RuntimeError, ValueError):
                continue
        _GLYPHS = frozenset(glyphs)
    return _GLYPHS


def _drawable(text: Any) -> str:
    """Figure text as matplotlib draws it without a warning: characters its fonts lack (say CJK in a joint name)
    become "?", and "$" is escaped so a user's name is never parsed as mathtext. Tables and captions keep the
    original text."""
    glyphs = _font_glyphs()
    drawn = (ch == "\n" or (ch.isprintable() and ord(ch) in glyphs) for ch in str(text))
    return "".join("\\$" if ch == "$" else ch if ok else "?" for ch, ok in zip(str(text), drawn))


# ---------------------------------------------------------------------------------------------------------
# down-sampling


#: Samples per line in the interactive view (a stride for trajectories, the max over each bin for deviations).
INTERACTIVE_POINTS = 400
#: Samples per line in the PNGs (a 4-inch panel at 110 dpi is 440 pixels wide).
PNG_POINTS = 1200


def _thinned(t: np.ndarray, values: np.ndarray, points: int) -> tuple[np.ndarray, np.ndarray]:
    """Every k-th sample so that about ``points`` remain (smooth responses lose nothing visible)."""
    stride = max(1, math.ceil(len(t) / points))
    return t[::stride], values[::stride]


def _strided(values: np.ndarray) -> tuple[np.ndarray, int]:
    stride = max(1, math.ceil(len(values) / INTERACTIVE_POINTS))
    return values[::stride], stride


def _binned_max(t: np.ndarray, values: np.ndarray, points: int = INTERACTIVE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(bin start times, max over each bin) for about ``points`` bins: a peak survives the down-sampling."""
    width = max(1, math.ceil(len(values) / points))
    cut = len(values) // width * width
    peaks = values[:cut].reshape(-1, width).max(axis=1)
    starts = t[:cut:width]
    if cut < len(values):
        peaks, starts = np.append(peaks, values[cut:].max()), np.append(starts, t[cut])
    return starts, peaks
