"""One colour per meaning, axis titles with units, and the presentation scale of every plot.

The explorer's plots (uPlot, through viser) and its 3-D scene share these colours, so a
colour means the same thing everywhere:

========== ============================================================== =========
meaning    where                                                          colour
========== ============================================================== =========
window     the 30 observed steps (and the MPC's 30 excitation steps)      blue
truth      what the simulated pendulum does (also the MPC's closed loop)  green
prediction the model's prediction (mean; band: posterior samples)         orange
plan       the MPC's 24-step plan                                         magenta
reference  the same swing-up solved with the true dynamics (iLQR)         black
torque     torques applied                                                dark grey
stale      a result whose parameters are no longer the controls'         light grey
========== ============================================================== =========

``scale`` is 1 for the normal view and :data:`PRESENTATION` for the lecture hall: tick
labels ≥ 16 px, axis titles ≥ 18 px, lines about twice as thick.
"""

from __future__ import annotations

import math

#: presentation scale: fonts and line widths multiplied by this
PRESENTATION = 1.5

CSS = {
    "window": "#2f6fd0",
    "truth": "#1a9641",
    "prediction": "#e6701a",
    "band": "rgba(230,112,26,0.22)",
    "plan": "#c2399f",
    "reference": "#1c1c22",
    "torque": "#505058",
    "now": "#9a9aa2",
    "circle": "#a0a0a8",
    "muted": "rgba(120,120,130,0.55)",
    "samples": "rgba(230,112,26,0.35)",
    "stale": "#c4c4ca",
    "stale_band": "rgba(180,180,188,0.25)",
}

RGB = {
    "window": (47, 111, 208),
    "truth": (26, 150, 65),
    "prediction": (230, 112, 26),
    "plan": (194, 57, 159),
    "reference": (28, 28, 34),
    "pivot": (50, 50, 60),
    "grid": (205, 205, 212),
}

#: legends name the series without the live values under the cursor
LEGEND = {"show": True, "live": False}


def font(scale: float, bold: bool = False) -> str:
    """A canvas font: 12 px at scale 1, 18 px at the presentation scale."""
    return f"{'bold ' if bold else ''}{round(12 * scale)}px system-ui, sans-serif"


#: θ ticks at multiples of π/2: the swing-up's range (0 = upright) and the identification's (π = hanging)
PI_TICKS_UPRIGHT = ((-math.pi, "−π"), (-math.pi / 2, "−π/2"), (0.0, "0"), (math.pi / 2, "π/2"), (math.pi, "π"))
PI_TICKS_HANGING = ((0.0, "0"), (math.pi / 2, "π/2"), (math.pi, "π"), (1.5 * math.pi, "3π/2"), (2 * math.pi, "2π"))


def axes(x_title: str, y_title: str, scale: float = 1.0, right: tuple[str, str] | None = None,
         strip: bool = False, y_ticks: tuple[tuple[float, str], ...] | None = None) -> tuple[dict, ...]:
    """uPlot axes with titles (units in them) and fonts for ``scale``; an empty ``x_title``
    leaves room only for the tick labels; ``right`` = (title, scale key) adds a second y axis
    on the right; ``strip``: tight axes for a low plot (the torque strips); ``y_ticks``:
    fixed (value, label) ticks of the y axis (e.g. :data:`PI_TICKS_UPRIGHT`)."""
    size = round(44 * scale)
    common = {"font": font(scale), "labelFont": font(scale * 1.08, bold=True), "labelSize": round(22 * scale),
              "size": size, "labelGap": 2}
    if strip:  # a low plot: tight axes, so most of its height is the curve
        common.update(size=round(26 * scale), labelSize=round(16 * scale), labelFont=font(scale, bold=True))
    x_axis = {**common, "label": x_title}
    if not x_title:  # the plot below carries the time axis' title
        x_axis.update(labelSize=0, size=round(28 * scale))
    y_axis = {**common, "label": y_title}
    if y_ticks is not None:
        y_axis.update(splits=[v for v, _ in y_ticks], values=[label for _, label in y_ticks])
    out = [x_axis, y_axis]
    if right is not None:
        out.append({**common, "label": right[0], "scale": right[1], "side": 1, "grid": {"show": False}})
    return tuple(out)


def line(label: str, meaning: str, scale: float = 1.0, width: float = 2.0, stale: bool = False,
         **extra: object) -> dict:
    """A line series in the colour of ``meaning`` (grey when ``stale``)."""
    stroke = CSS["stale"] if stale else CSS[meaning]
    return {"label": label, "stroke": stroke, "width": width * (1.0 + (scale - 1.0) * 2.0), "points": {"show": False},
            **extra}


def dots(label: str, meaning: str, size: float, scale: float = 1.0, ring: bool = False, stale: bool = False) -> dict:
    """A points-only series (no line); ``ring``: hollow circles."""
    color = CSS["stale"] if stale else CSS[meaning]
    points = {"show": True, "size": size * scale, "fill": "rgba(0,0,0,0)" if ring else color, "stroke": color,
              "width": 2.0 * scale if ring else 1.0}
    return {"label": label, "stroke": color, "width": 0, "points": points}


def hidden(label: str = "") -> dict:
    """A series that draws nothing: the lower edge of a band (the legends are
    :func:`legend_html`, which name the band once)."""
    return {"label": label, "stroke": "rgba(0,0,0,0)", "width": 0, "points": {"show": False}}


#: how a legend key is drawn: a line, a dashed line, a dot, a ring or a band
KEYS = {"line": "border-top:{w}px solid {c};width:22px;height:0",
        "dash": "border-top:{w}px dashed {c};width:22px;height:0",
        "dot": "background:{c};width:10px;height:10px;border-radius:50%",
        "ring": "border:2px solid {c};width:10px;height:10px;border-radius:50%",
        "band": "background:{c};width:22px;height:10px"}


def legend_html(items: list[tuple[str, str, str]], scale: float = 1.0, note: str = "") -> str:
    """A legend for a plot (its own uPlot legend is off): ``(label, meaning, key)`` items with
    ``key`` one of :data:`KEYS`, one entry per meaning (the posterior band is one entry),
    and an optional plain ``note`` first."""
    width = round(2 * (1.0 + (scale - 1.0) * 2.0))
    spans = [f'<span class="vc-note">{note}</span>'] if note else []
    for label, meaning, key in items:
        color = CSS["band"].replace("0.22", "0.45") if key == "band" else CSS[meaning]
        style = KEYS[key].format(w=width, c=color)
        spans.append(f'<span class="vc-key"><i style="display:inline-block;{style}"></i>{label}</span>')
    return '<div class="vc-legend">' + "".join(spans) + "</div>"


def stylesheet(scale: float) -> str:
    """CSS for the viser page: the explorer's legends and titles; at the presentation scale
    every text of the panels ≥ 16 px."""
    px = round(13 + 3 * (scale - 1) / 0.5)
    rules = [".vc-legend{display:flex;flex-wrap:wrap;gap:2px 14px;align-items:center;font-size:%dpx;"
             "margin:2px 0 6px 0;line-height:1.3}" % px,
             ".vc-key{display:inline-flex;align-items:center;gap:5px;white-space:nowrap}",
             ".vc-note{color:#555;white-space:nowrap}",
             ".vc-caption{font-size:%dpx;font-weight:600;margin-top:2px}" % px,
             ".u-title{font-size:%dpx;font-weight:600}" % round(14 * scale)]
    if scale > 1.0:
        rules += ["html{--mantine-font-size-xs:16px;--mantine-font-size-sm:17px;--mantine-font-size-md:18px}",
                  "body,.mantine-Text-root,.mantine-InputWrapper-label,.mantine-Button-label,"
                  ".mantine-Slider-markLabel,label,p,li,td,th,input,button{font-size:17px !important}"]
    return "<style>" + "".join(rules) + "</style>"
