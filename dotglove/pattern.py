"""``dotglove glove design`` and ``dotglove glove print``: a glove people can make.

``design`` places the dots as :func:`handmodel.generate_glove` does and chooses their
hues so that neighbourhoods are distinctive (:mod:`handmodel.design`); it prints the
objective and how often the true dot beats every same-hue rival under eq. (1) and
eq. (2), for the designed hues and for the greedy hues of the same positions.

``print`` draws the glove's dots on the skin's 12 flattened panels
(:mod:`handmodel.panels`: palm, back, each digit's front and back) at 1:1 on pages of a
chosen paper size, with panel names, joint lines, seam ticks every centimetre (front and
back panel tick at the same heights), each panel's origin cross, a 50 mm scale bar and
the colour key, through matplotlib's PDF or SVG backend (PNG for a preview). A dot is
drawn where :func:`handmodel.panels.flatten` puts its glove-file position, so mapping the
printed centre back with :func:`handmodel.panels.unflatten` gives that position again.
Print at 100 % (no "fit to page"); ``--mirror`` flips every panel for iron-on transfer
paper, which is ironed face down.
"""

from __future__ import annotations

import argparse
import colorsys
import json
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from handmodel import HUES_DEG, DotGloveError, Glove, HandDimensions, HandSurface, load_glove
from handmodel.design import DesignOptions, design_hues, score_glove
from handmodel.panels import PANELS, FlatPoints, flatten, panel_marks, panel_outline, unflatten

#: Paper sizes [mm] (portrait width, height).
PAPERS: dict[str, tuple[float, float]] = {
    "a4": (210.0, 297.0),
    "a3": (297.0, 420.0),
    "letter": (215.9, 279.4),
}
SCALE_BAR_MM = 50.0
HUE_NAMES: dict[float, str] = {
    0.0: "red",
    30.0: "orange",
    90.0: "chartreuse",
    120.0: "green",
    150.0: "spring green",
    180.0: "cyan",
    210.0: "azure",
    240.0: "blue",
    270.0: "violet",
    300.0: "magenta",
    330.0: "rose",
}
_MARGIN_MM = 10.0
_GAP_MM = 6.0
_LABEL_MM = 7.0  # above a panel: its name
_FOOTER_MM = 30.0  # below the panels: scale bar, colour key, title
_PRINT_SAT, _PRINT_VAL = 1.0, 0.9
_OFF_SKIN_WARN_M = 0.0005


def hue_rgb(hue_deg: float) -> tuple[float, float, float]:
    """The printed colour of a dot hue (HSV saturation 1, value 0.9), RGB in 0..1."""
    return colorsys.hsv_to_rgb((hue_deg % 360.0) / 360.0, _PRINT_SAT, _PRINT_VAL)


@dataclass(frozen=True)
class PanelPlacement:
    """Where a panel's origin sits on its page [mm from the page's lower left corner]."""

    name: str
    page: int
    origin_mm: tuple[float, float]


@dataclass(frozen=True)
class PatternLayout:
    """Panels placed on pages.

    Attributes
    ----------
    paper_mm : (float, float)
        Page width and height [mm] (the orientation that needs fewer pages).
    placements : tuple of PanelPlacement
    n_pages : int
    """

    paper_mm: tuple[float, float]
    placements: tuple[PanelPlacement, ...]
    n_pages: int


def _shelf(sizes: list[tuple[float, float]], w: float, h: float) -> list[tuple[int, float, float]]:
    """(page, x, y) of each box's lower-left corner, packed in rows top down [mm]."""
    out = []
    page, x, top, row_h = 0, _MARGIN_MM, h - _MARGIN_MM, 0.0
    bottom = _MARGIN_MM + _FOOTER_MM
    for bw, bh in sizes:
        if bw > w - 2 * _MARGIN_MM or bh > h - _MARGIN_MM - bottom:
            raise DotGloveError(
                f"a panel of {bw:.0f} x {bh:.0f} mm does not fit on a {w:.0f} x {h:.0f} mm page"
            )
        if x + bw > w - _MARGIN_MM:  # next row
            x, top, row_h = _MARGIN_MM, top - row_h - _GAP_MM, 0.0
        if top - bh < bottom:  # next page
            page, x, top, row_h = page + 1, _MARGIN_MM, h - _MARGIN_MM, 0.0
        out.append((page, x, top - bh))
        x += bw + _GAP_MM
        row_h = max(row_h, bh)
    return out


def layout_pattern(surface: HandSurface, paper: str = "a4") -> PatternLayout:
    """Place the 12 panels on as few pages of ``paper`` as fit (either orientation)."""
    if paper not in PAPERS:
        raise DotGloveError(f"unknown paper {paper!r}; choose one of {', '.join(PAPERS)}")
    boxes = []
    for name in PANELS:
        o = panel_outline(surface, name) * 1e3
        lo, hi = o.min(axis=0), o.max(axis=0)
        boxes.append((lo, hi))
    sizes = [(hi[0] - lo[0], hi[1] - lo[1] + _LABEL_MM) for lo, hi in boxes]
    best = None
    for w, h in (PAPERS[paper], PAPERS[paper][::-1]):
        try:
            spots = _shelf(sizes, w, h)
        except DotGloveError:
            continue
        if best is None or spots[-1][0] < best[1][-1][0]:
            best = ((w, h), spots)
    if best is None:
        raise DotGloveError(f"the panels of this hand do not fit on {paper} paper; try a3")
    (w, h), spots = best
    placements = tuple(
        PanelPlacement(name, page, (float(x - lo[0]), float(y - lo[1])))
        for name, (page, x, y), (lo, _) in zip(PANELS, spots, boxes, strict=True)
    )
    return PatternLayout((w, h), placements, spots[-1][0] + 1)


def _panel_title(name: str, mirror: bool) -> str:
    if name == "palm":
        text = "palm (palmar side)"
    elif name == "back":
        text = "back of the hand"
    else:
        digit, side = name.split("_")
        text = f"{digit} {'front (palmar)' if side == 'front' else 'back (dorsal)'}"
    return text + (" · mirrored" if mirror else "")


def _draw_page(
    fig: Any,
    glove: Glove,
    surface: HandSurface,
    lay: PatternLayout,
    page: int,
    flat: FlatPoints,
    mirror: bool,
) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Polygon

    w, h = lay.paper_mm
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0.0, w)
    ax.set_ylim(0.0, h)
    ax.set_axis_off()
    sx = -1.0 if mirror else 1.0
    r_mm = glove.dot_radius_m * 1e3
    thin = {"color": "0.35", "linewidth": 0.4}
    for pl in lay.placements:
        if pl.page != page:
            continue
        ox, oy = pl.origin_mm
        k = PANELS.index(pl.name)
        outline = panel_outline(surface, pl.name) * 1e3
        xy = np.column_stack([ox + sx * outline[:, 0], oy + outline[:, 1]])
        ax.add_patch(
            Polygon(
                xy,
                closed=True,
                fill=False,
                edgecolor="black",
                linewidth=0.5,
                gid=f"outline-{pl.name}",
            )
        )
        marks = panel_marks(surface, pl.name)
        for label, (x0, y0), (x1, y1) in marks.lines:
            xs = [ox + sx * x0 * 1e3, ox + sx * x1 * 1e3]
            ys = [oy + y0 * 1e3, oy + y1 * 1e3]
            ax.add_line(Line2D(xs, ys, linestyle=(0, (2, 1.5)), **thin))
            ax.text(
                xs[1] + 0.8 * sx,
                ys[1],
                label,
                fontsize=4.5,
                color="0.35",
                va="center",
                ha="left" if sx > 0 else "right",
            )
        for cm, (x0, y0), (x1, y1) in marks.seam_ticks:
            xs = [ox + sx * x0 * 1e3, ox + sx * x1 * 1e3]
            ys = [oy + y0 * 1e3, oy + y1 * 1e3]
            ax.add_line(Line2D(xs, ys, **thin))
            if x0 > 0:
                ax.text(
                    xs[1] - 0.5 * sx,
                    ys[1],
                    str(cm),
                    fontsize=3.5,
                    color="0.35",
                    va="center",
                    ha="right" if sx > 0 else "left",
                )
        ax.add_line(Line2D([ox - 2, ox + 2], [oy, oy], gid=f"origin-{pl.name}-x", **thin))
        ax.add_line(Line2D([ox, ox], [oy - 2, oy + 2], gid=f"origin-{pl.name}-y", **thin))
        top = oy + outline[:, 1].max()
        ax.text(
            ox,
            top + 2.0,
            _panel_title(pl.name, mirror),
            fontsize=7,
            ha="center",
            va="bottom",
            gid=f"title-{pl.name}",
        )
        for i in np.flatnonzero(flat.panel == k):
            cx = ox + sx * flat.xy_m[i, 0] * 1e3
            cy = oy + flat.xy_m[i, 1] * 1e3
            ax.add_patch(
                Circle(
                    (cx, cy),
                    r_mm,
                    facecolor=hue_rgb(glove.hue_deg[i]),
                    edgecolor="none",
                    gid=f"dot-{int(glove.ids[i])}",
                )
            )
    # footer: scale bar, colour key, title
    y_bar = _MARGIN_MM + 20.0
    x0 = _MARGIN_MM
    ax.add_line(
        Line2D(
            [x0, x0 + SCALE_BAR_MM],
            [y_bar, y_bar],
            color="black",
            linewidth=1.0,
            solid_capstyle="butt",
            gid="scalebar",
        )
    )
    for x in (x0, x0 + SCALE_BAR_MM):
        ax.add_line(Line2D([x, x], [y_bar - 1.5, y_bar + 1.5], color="black", linewidth=0.5))
    ax.text(
        x0 + 0.5 * SCALE_BAR_MM,
        y_bar + 2.0,
        f"{SCALE_BAR_MM:g} mm",
        fontsize=7,
        ha="center",
        va="bottom",
        gid="scalebar-label",
    )
    kx = x0 + SCALE_BAR_MM + 12.0
    step = min(22.0, (w - kx - _MARGIN_MM) / len(HUES_DEG))
    for n, hue in enumerate(HUES_DEG):
        cx = kx + n * step
        ax.add_patch(Circle((cx, y_bar), r_mm, facecolor=hue_rgb(hue), edgecolor="none"))
        rgb = "#{:02x}{:02x}{:02x}".format(*(round(255 * c) for c in hue_rgb(hue)))
        ax.text(
            cx,
            y_bar - r_mm - 1.5,
            f"{HUE_NAMES.get(hue, '')}\n{hue:g}°\n{rgb}",
            fontsize=4.5,
            ha="center",
            va="top",
            linespacing=1.2,
        )
    dims = glove.dims
    ax.text(
        x0,
        _MARGIN_MM,
        f"dotglove pattern · glove seed {glove.seed}, {len(glove)} dots of "
        f"{2 * r_mm:g} mm, hand {dims.length_m * 1e3:.0f} × {dims.breadth_m * 1e3:.0f} mm · "
        f"print at 100 % (no fit to page), check the {SCALE_BAR_MM:g} mm bar · "
        f"page {page + 1} of {lay.n_pages}",
        fontsize=6,
        ha="left",
        va="bottom",
    )


def page_paths(out: Path, n_pages: int) -> list[Path]:
    """The files :func:`write_pattern` writes: one PDF, or one SVG/PNG per page."""
    if out.suffix.lower() == ".pdf" or n_pages == 1:
        return [out]
    return [out.with_name(f"{out.stem}-{k + 1}{out.suffix}") for k in range(n_pages)]


def write_pattern(
    glove: Glove, out: str | Path, *, paper: str = "a4", mirror: bool = False, dpi: float = 150
) -> dict[str, Any]:
    """Draw the glove's printable pattern into ``out`` (.pdf, .svg or .png).

    A PDF holds every page; SVG and PNG write one file per page (``NAME-1.svg``, ...)
    when there is more than one. Returns a summary: files, pages, panels per page, dots,
    the scale bar, how far the glove's dots lie off the skin and how much the panels
    stretch neighbour distances.
    """
    out = Path(out)
    fmt = out.suffix.lower().lstrip(".")
    if fmt not in ("pdf", "svg", "png"):
        raise DotGloveError(f"--out must end in .pdf, .svg or .png, got {out.name!r}")
    if not out.parent.is_dir():
        raise DotGloveError(f"the folder of {str(out)!r} does not exist")
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    surface = HandSurface(glove.dims, glove.hand_side)
    flat = flatten(surface, glove.p_rest_m)
    off_skin = np.linalg.norm(unflatten(surface, flat) - glove.p_rest_m, axis=1)
    lay = layout_pattern(surface, paper)
    paths = page_paths(out, lay.n_pages)
    w, h = lay.paper_mm
    rc = {"pdf.fonttype": 42, "svg.fonttype": "none", "svg.hashsalt": "dotglove"}
    meta = {"pdf": {"CreationDate": None, "Creator": "dotglove"}, "svg": {"Date": None}}
    with matplotlib.rc_context(rc):
        figs = []
        for page in range(lay.n_pages):
            fig = Figure(figsize=(w / 25.4, h / 25.4))
            _draw_page(fig, glove, surface, lay, page, flat, mirror)
            figs.append(fig)
        if fmt == "pdf":
            from matplotlib.backends.backend_pdf import PdfPages

            with PdfPages(paths[0], metadata=meta["pdf"]) as pdf:
                for fig in figs:
                    pdf.savefig(fig)
        else:
            for fig, path in zip(figs, paths, strict=True):
                fig.savefig(path, format=fmt, dpi=dpi, metadata=meta.get(fmt))
    # how much the unrolled panels stretch the distance between neighbouring dots
    pairs = cKDTree(glove.p_rest_m).query_pairs(0.010, output_type="ndarray")
    same = flat.panel[pairs[:, 0]] == flat.panel[pairs[:, 1]] if len(pairs) else np.zeros(0, bool)
    pairs = pairs[same]
    stretch = np.zeros(0)
    if len(pairs):
        d3 = np.linalg.norm(glove.p_rest_m[pairs[:, 0]] - glove.p_rest_m[pairs[:, 1]], axis=1)
        d2 = np.linalg.norm(flat.xy_m[pairs[:, 0]] - flat.xy_m[pairs[:, 1]], axis=1)
        stretch = np.abs(d2 / d3 - 1.0) * 100
    return {
        "files": [str(p) for p in paths],
        "paper_mm": [round(w, 1), round(h, 1)],
        "pages": lay.n_pages,
        "panels_per_page": [
            [pl.name for pl in lay.placements if pl.page == k] for k in range(lay.n_pages)
        ],
        "dots": len(glove),
        "mirrored": mirror,
        "scale_bar_mm": SCALE_BAR_MM,
        "dots_off_skin_mm_max": round(float(off_skin.max()) * 1e3, 3) if len(glove) else 0.0,
        "neighbour_distance_stretch_percent": {
            "median": round(float(np.median(stretch)), 2) if stretch.size else None,
            "p95": round(float(np.percentile(stretch, 95)), 2) if stretch.size else None,
            "max": round(float(stretch.max()), 2) if stretch.size else None,
        },
    }


# --------------------------------------------------------------------------- CLI


def _out(doc: Any) -> None:
    sys.stdout.write(json.dumps(doc, indent=2) + "\n")


def _cmd_design(args: argparse.Namespace) -> int:
    from handmodel import generate_glove, save_glove

    out = Path(args.out)
    if not out.parent.is_dir():
        raise DotGloveError(f"the folder of {str(out)!r} does not exist")
    default = HandDimensions()
    dims = HandDimensions(
        args.hand_length_mm * 1e-3 if args.hand_length_mm else default.length_m,
        args.hand_breadth_mm * 1e-3 if args.hand_breadth_mm else default.breadth_m,
    )
    options = DesignOptions(sweeps=args.sweeps)
    t0 = time.perf_counter()
    start = generate_glove(
        dims, n_dots=args.dots, dot_radius_m=args.dot_radius_mm * 1e-3, seed=args.seed
    )
    hue, report = design_hues(start, options, seed=args.seed)
    glove = replace(start, hue_index=hue)
    save_glove(glove, out)
    summary = {
        "glove": str(out),
        "seed": args.seed,
        "dots": len(glove),
        "hand_mm": [round(dims.length_m * 1e3, 1), round(dims.breadth_m * 1e3, 1)],
        "objective": {
            "greedy_hues": round(report.objective_start, 4),
            "designed": round(report.objective_end, 4),
            "what": "soft count of same-hue rivals that beat the true dot, per view, saturated",
        },
        "dots_recoloured_per_sweep": list(report.moved),
        "designed": score_glove(glove, options, seed=args.seed),
        "greedy_hues_same_dots": score_glove(start, options, seed=args.seed),
        "hue_counts": np.bincount(hue, minlength=len(HUES_DEG)).tolist(),
        "seconds": round(time.perf_counter() - t0, 1),
    }
    _out(summary)
    return 0


def _cmd_print(args: argparse.Namespace) -> int:
    glove = load_glove(args.glove)
    summary = write_pattern(glove, args.out, paper=args.paper, mirror=args.mirror)
    if summary["dots_off_skin_mm_max"] > _OFF_SKIN_WARN_M * 1e3:
        sys.stderr.write(
            f"dotglove: warning: some dots lie up to {summary['dots_off_skin_mm_max']} mm off "
            "the skin of this hand size; they are printed at their nearest skin point\n"
        )
    _out(summary)
    return 0


def register(sub: Any) -> argparse.ArgumentParser:
    """Add the ``glove`` command (``design``, ``print``) to the CLI's subparsers object."""
    text = "make a glove: design its dot colours, print its pattern"
    p = sub.add_parser("glove", help=text, description=__doc__.split("\n\n")[0])
    gsub = p.add_subparsers(dest="glove_command", metavar="{design,print}", required=True)
    d = gsub.add_parser(
        "design", help="place dots and choose their hues so neighbourhoods are distinctive"
    )
    d.add_argument("--out", required=True, help="glove file to write (JSON, version 1)")
    d.add_argument("--seed", type=int, default=0, help="seed of placement and design (0)")
    d.add_argument("--dots", type=int, default=1000, help="number of dots (1000)")
    d.add_argument("--dot-radius-mm", type=float, default=2.5, help="dot radius [mm] (2.5)")
    d.add_argument(
        "--hand-length-mm",
        type=float,
        default=None,
        help="wrist crease to middle fingertip [mm] (default 193.3)",
    )
    d.add_argument(
        "--hand-breadth-mm",
        type=float,
        default=None,
        help="across the knuckles [mm] (default 88.3)",
    )
    d.add_argument(
        "--sweeps",
        type=int,
        default=DesignOptions.sweeps,
        help=f"design passes over all dots ({DesignOptions.sweeps})",
    )
    d.set_defaults(func=_cmd_design)
    q = gsub.add_parser("print", help="draw the glove's dots on flat panels at 1:1 (PDF/SVG)")
    q.add_argument("glove", help="glove file (e.g. from `dotglove glove design`)")
    q.add_argument("--out", required=True, help="pattern.pdf, pattern.svg or a .png preview")
    q.add_argument("--paper", choices=tuple(PAPERS), default="a4", help="paper size (a4)")
    q.add_argument(
        "--mirror",
        action="store_true",
        help="mirror every panel (iron-on transfer paper is ironed face down)",
    )
    q.set_defaults(func=_cmd_print)
    return p
