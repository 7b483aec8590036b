"""A study's outputs (CSV, JSON, summary, plots) and the ``dotglove study`` command."""

from __future__ import annotations

import argparse
import csv
import json
import logging
import sys
from pathlib import Path
from typing import Any

from dotglove.study.results import (
    DROP_KINDS,
    FILES,
    KINDS,
    METHODS,
    METRICS,
    WRONG_KINDS,
    StudyError,
    StudyOptions,
    StudyResult,
)
from dotglove.study.run import run_study

log = logging.getLogger(__name__)

# ------------------------------------------------------------------------------ outputs


def plot_study(result: StudyResult, path: str | Path, metric: str = "fingertip_mm") -> Path:
    """Median ``metric`` against the identification error rate, one line per kind.

    Left panel: wrong labels (x = share of wrong labels), with the end-to-end methods as
    markers; right panel: dropped dots (x = share unlabelled). Solid lines: Kalman prior;
    dashed: no prior. The y axis is logarithmic.
    """
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    units = {"fingertip_mm": "mm", "joint_deg": "deg", "wrist_mm": "mm", "wrist_deg": "deg"}
    fig = Figure(figsize=(10, 4.2), dpi=90, layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    colours = dict(zip(KINDS, [f"C{i}" for i in range(10)], strict=False))
    panels = ((axes[0], WRONG_KINDS, "wrong labels"), (axes[1], DROP_KINDS, "dropped dots"))
    for ax, kinds, title in panels:
        for kind in kinds:
            for prior in (True, False):
                rows = result.series(kind, prior)
                pts = [(r.error_rate * 100, r.pose[metric]["median"]) for r in rows]
                # No pose at all (every fit rejected): an x on the top edge.
                lost = [x for x, y in pts if y is None]
                if lost:
                    ax.plot(
                        lost,
                        [0.97] * len(lost),
                        "x",
                        color=colours[kind],
                        ms=8 if prior else 5,
                        transform=ax.get_xaxis_transform(),
                        label="_nolegend_",
                    )
                pts = [(x, y) for x, y in pts if y is not None and y > 0]
                if not pts:
                    continue
                x, y = zip(*pts, strict=True)
                ax.plot(
                    x,
                    y,
                    ls="-" if prior else "--",
                    marker="o" if prior else ".",
                    color=colours[kind],
                    label=kind if prior else "_nolegend_",
                )
        ax.set_title(f"{title} (solid/filled: Kalman prior; dashed/hollow: none)", fontsize=9)
        ax.set_xlabel(f"identification error rate: {title} [%]  (x on top: no pose)")
        ax.grid(True, alpha=0.3)
        if metric == "fingertip_mm":
            ax.axhline(result.options.tip_threshold_mm, color="k", lw=0.8, ls=":")
    markers = {"e2e_eq1": "s", "e2e_eq2": "^", "e2e_tracking": "*"}
    for r in result.results:
        if r.condition.kind in METHODS:
            y, transform = r.pose[metric]["median"], axes[0].transData
            if not y:  # no pose: on the top edge
                y, transform = 0.97, axes[0].get_xaxis_transform()
            axes[0].plot(
                r.wrong_rate * 100,
                y,
                transform=transform,
                marker=markers[r.condition.kind],
                ms=9,
                ls="none",
                mfc="k" if r.condition.prior else "none",
                mec="k",
                label=f"{r.condition.kind[4:]} (end to end)" if r.condition.prior else "_nolegend_",
            )
    axes[0].set_yscale("log")
    axes[0].set_ylabel(f"median {metric.rsplit('_', 1)[0]} error [{units[metric]}]")
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6.5, ncol=2)
    fig.suptitle(
        f"dotglove study: {result.take} ({result.frames} frames, seed {result.options.seed})",
        fontsize=10,
    )
    path = Path(path)
    fig.savefig(path)
    return path


def write_study(result: StudyResult, out_dir: str | Path, *, plots: bool = True) -> dict[str, Path]:
    """Write ``study.csv``, ``study.json``, ``summary.txt`` and (optionally) the PNG plots.

    Returns the written paths by role (keys of :data:`FILES`).
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StudyError(f"cannot create output folder {str(out)!r}: {exc.strerror}") from exc
    paths = {k: out / v for k, v in FILES.items()}
    rows = [r.row() for r in result.results]
    with paths["csv"].open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    paths["json"].write_text(json.dumps(result.to_json(), indent=2) + "\n")
    paths["summary"].write_text(result.summary() + "\n")
    if plots:
        plot_study(result, paths["fingertip_plot"], "fingertip_mm")
        _plot_grid(result, paths["pose_plot"])
    else:
        del paths["fingertip_plot"], paths["pose_plot"]
    return paths


def _plot_grid(result: StudyResult, path: Path) -> Path:
    """All four metrics (median) against the error rate, Kalman prior solid, none dashed."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 8), dpi=80, layout="constrained")
    axes = fig.subplots(2, 4)
    labels = {
        "joint_deg": "joint [deg]",
        "fingertip_mm": "fingertip [mm]",
        "wrist_mm": "wrist [mm]",
        "wrist_deg": "wrist [deg]",
    }
    for row, (kinds, what) in enumerate(((WRONG_KINDS, "wrong"), (DROP_KINDS, "dropped"))):
        for col, metric in enumerate(METRICS):
            ax = axes[row, col]
            for i, kind in enumerate(KINDS):
                if kind not in kinds:
                    continue
                for prior in (True, False):
                    rows = result.series(kind, prior)
                    pts = [(r.error_rate * 100, r.pose[metric]["median"]) for r in rows]
                    pts = [(x, y) for x, y in pts if y is not None]
                    if pts:
                        x, y = zip(*pts, strict=True)
                        ax.plot(x, y, ls="-" if prior else "--", color=f"C{i}", label=kind)
            ax.set_xlabel(f"{what} [%]", fontsize=8)
            ax.set_title(f"median {labels[metric]}", fontsize=9)
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=7)
        handles, names = axes[row, 0].get_legend_handles_labels()
        if handles:
            uniq = dict(zip(names, handles, strict=True))
            axes[row, 0].legend(uniq.values(), uniq.keys(), fontsize=6)
    fig.suptitle("pose error against identification error (solid: Kalman prior, dashed: none)")
    fig.savefig(path)
    return path


# ----------------------------------------------------------------------------------- CLI


def parse_percentages(text: str, what: str = "rates") -> tuple[float, ...]:
    """``"0,5,10"`` (percent) -> ``(0.0, 0.05, 0.1)``; :class:`StudyError` if malformed."""
    try:
        vals = tuple(float(t) / 100.0 for t in text.split(",") if t.strip())
    except ValueError:
        raise StudyError(
            f"--{what} must be comma-separated percentages like 0,5,10, got {text!r}"
        ) from None
    if not vals or not all(0.0 <= v <= 1.0 for v in vals):
        raise StudyError(f"--{what} must be percentages between 0 and 100, got {text!r}")
    return vals


def _cmd_study(args: argparse.Namespace) -> int:
    from capture import read_take

    kinds = tuple(args.kinds.split(",")) if args.kinds else tuple(KINDS)
    options = StudyOptions(
        rates=parse_percentages(args.rates, "rates"),
        drop_rates=parse_percentages(args.drop_rates, "drop-rates"),
        kinds=kinds,
        end_to_end=not args.no_images,
        n_frames=args.frames,
        seed=args.seed,
    )
    take = read_take(args.take)
    result = run_study(take, options, progress=not args.quiet)
    paths = write_study(result, args.out, plots=not args.no_plots)
    sys.stdout.write(result.summary() + "\n")
    for role, p in paths.items():
        sys.stdout.write(f"{role:<15} {p}\n")
    return 0


def register(sub: Any) -> argparse.ArgumentParser:
    """Add the ``study`` subcommand to the CLI's subparsers object."""
    text = "how identification errors affect the fitted pose (on a take with truth)"
    p = sub.add_parser(
        "study", help=text, description=__doc__.split("\n\n")[0] if __doc__ else text
    )
    p.add_argument("take", help="take folder with truth.npz (e.g. from `dotglove synth`)")
    p.add_argument("--out", required=True, help="output folder (CSV, JSON, summary, plots)")
    p.add_argument("--seed", type=int, default=0, help="seed of noise and injected errors")
    p.add_argument(
        "--rates",
        default="0,5,10,20,30,50",
        help="wrong-label rates [%%] (default 0,5,10,20,30,50)",
    )
    p.add_argument(
        "--drop-rates", default="0,10,20,30,50,70", help="dropped-dot rates [%%] (default 0..70)"
    )
    p.add_argument("--kinds", default=None, help=f"comma-separated subset of {','.join(KINDS)}")
    p.add_argument("--frames", type=int, default=None, help="use the first N frames")
    p.add_argument(
        "--no-images",
        action="store_true",
        help="skip the end-to-end part (identification from the take's images)",
    )
    p.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_study)
    return p
