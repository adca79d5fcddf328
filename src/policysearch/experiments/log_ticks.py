"""Tick labels of the figures' log axes as plain text: ``10⁻³``, ``2×10⁴``.

matplotlib's ``LogFormatterSciNotation`` writes mathtext (``$\\mathdefault{10^{-3}}$``), whose
parsing was a quarter of a figure's drawing time; its tick objects, eight a decade, another
quarter. ``plain_log_labels`` keeps the formatter's choice of labels and writes them without
mathtext, and thins the minor ticks of a wide axis.
"""

from __future__ import annotations

import re

import numpy as np

_SUPERSCRIPTS = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")


def plain_tick_text(label: str) -> str:
    """A log axis's mathtext tick label (``$\\mathdefault{2\\times10^{-3}}$``) as plain text
    (``2×10⁻³``), which needs no mathtext parse (a quarter of a figure's drawing time); a label
    of another form is returned as it is."""
    match = re.fullmatch(r"\$\\mathdefault\{(-?)([0-9.]+\\times)?(?:(10)\^\{(-?\d+)\}|([0-9.e+-]+))\}\$", label)
    if match is None:
        return label
    sign, coefficient, base, exponent, number = match.groups()
    text = (coefficient or "").replace("\\times", "×") + (base + exponent.translate(_SUPERSCRIPTS) if base else number)
    return ("−" if sign else "") + text  # mathtext's minus sign


def plain_log_labels(ax) -> None:
    """The log y axis's default tick labels (matplotlib's ``LogFormatterSciNotation``, major and
    minor) written as ``plain_tick_text``; over more than 3 decades, minor ticks (and grid lines)
    at 2 and 5 only, not at 2-9: 8 a decade crowd the grid and cost a tick object each."""
    from matplotlib.ticker import LogFormatterSciNotation, LogLocator

    class Plain(LogFormatterSciNotation):
        def __call__(self, x, pos=None):
            return plain_tick_text(super().__call__(x, pos))

    ax.yaxis.set_major_formatter(Plain())
    ax.yaxis.set_minor_formatter(Plain(labelOnlyBase=False))
    low, high = ax.get_ylim()
    if np.log10(high / low) > 3:
        ax.yaxis.set_minor_locator(LogLocator(10.0, subs=(2.0, 5.0)))
