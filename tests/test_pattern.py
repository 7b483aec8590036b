"""The printable pattern: panels unrolled exactly, drawn 1:1, read back by other parsers."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from dotglove.cli import main
from dotglove.pattern import PAPERS, SCALE_BAR_MM, write_pattern
from handmodel import DotGloveError, HandSurface, generate_glove, save_glove
from handmodel.panels import PANELS, FlatPoints, flatten, panel_outline, unflatten

PT_PER_MM = 72.0 / 25.4
SVG = "{http://www.w3.org/2000/svg}"


def test_panels_unroll_and_roll_back_exactly(glove):
    surface = HandSurface(glove.dims)
    flat = flatten(surface, glove.p_rest_m)
    assert set(np.unique(flat.panel)) == set(range(len(PANELS)))
    back = unflatten(surface, flat)
    assert np.abs(back - glove.p_rest_m).max() < 1e-6
    # a dot is on a front panel exactly when the glove puts it on the palmar side
    front = np.array([n == "palm" or n.endswith("_front") for n in PANELS])
    np.testing.assert_array_equal(front[flat.panel], glove.side == 0)
    # every dot lies inside its panel's outline
    for k, name in enumerate(PANELS):
        inside = MplPath(panel_outline(surface, name)).contains_points(flat.xy_m[flat.panel == k])
        assert inside.all(), name


def test_flatten_handles_empty_and_bad_input():
    surface = HandSurface()
    assert flatten(surface, np.zeros((0, 3))).xy_m.shape == (0, 2)
    assert unflatten(surface, FlatPoints(np.zeros(0, int), np.zeros((0, 2)))).shape == (0, 3)
    with pytest.raises(DotGloveError, match="panel"):
        unflatten(surface, FlatPoints(np.array([99]), np.zeros((1, 2))))
    with pytest.raises(DotGloveError, match="finite"):
        flatten(surface, np.full((1, 3), np.nan))


def _numbers(d: str) -> np.ndarray:
    return np.array([float(v) for v in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", d)]).reshape(-1, 2)


@pytest.fixture(scope="module")
def svg(glove, tmp_path_factory):
    out = tmp_path_factory.mktemp("pattern") / "pattern.svg"
    summary = write_pattern(glove, out, paper="a3")
    assert summary["files"] == [str(out)] and summary["pages"] == 1
    return ET.parse(out).getroot()


def test_svg_page_panels_and_scale_bar(svg):
    w_mm, h_mm = PAPERS["a3"]
    assert float(svg.get("width").removesuffix("pt")) == pytest.approx(w_mm * PT_PER_MM)
    assert float(svg.get("height").removesuffix("pt")) == pytest.approx(h_mm * PT_PER_MM)
    groups = {g.get("id"): g for g in svg.iter(f"{SVG}g") if g.get("id")}
    for name in PANELS:
        assert f"outline-{name}" in groups and f"origin-{name}-x" in groups
        title = "".join(groups[f"title-{name}"].itertext())
        assert name.split("_")[0] in title or (name == "back" and "back" in title)
    bar = _numbers(groups["scalebar"].find(f"{SVG}path").get("d"))
    assert np.ptp(bar[:, 1]) == 0.0
    assert np.ptp(bar[:, 0]) / PT_PER_MM == pytest.approx(SCALE_BAR_MM, abs=0.01)
    assert "50 mm" in "".join(groups["scalebar-label"].itertext())


def test_svg_dots_map_back_onto_the_glove(svg, glove):
    _, h_mm = PAPERS["a3"]
    groups = {g.get("id"): g for g in svg.iter(f"{SVG}g") if g.get("id")}

    def page_mm(points_pt: np.ndarray) -> np.ndarray:  # SVG y points down
        return np.column_stack([points_pt[:, 0], h_mm * PT_PER_MM - points_pt[:, 1]]) / PT_PER_MM

    outlines, origins = {}, {}
    for name in PANELS:
        outlines[name] = MplPath(page_mm(_numbers(groups[f"outline-{name}"][0].get("d"))))
        cross = page_mm(_numbers(groups[f"origin-{name}-x"][0].get("d")))
        origins[name] = cross.mean(axis=0)
    surface = HandSurface(glove.dims)
    panel = np.zeros(len(glove), dtype=np.int64)
    xy_mm = np.zeros((len(glove), 2))
    for k, dot_id in enumerate(glove.ids):
        ring = page_mm(_numbers(groups[f"dot-{dot_id}"][0].get("d")))
        centre = 0.5 * (ring.min(axis=0) + ring.max(axis=0))
        assert 0.5 * (np.ptp(ring[:, 0])) == pytest.approx(glove.dot_radius_m * 1e3, abs=0.01)
        (name,) = [n for n in PANELS if outlines[n].contains_point(centre)]
        panel[k] = PANELS.index(name)
        xy_mm[k] = centre - origins[name]
    back = unflatten(surface, FlatPoints(panel, xy_mm * 1e-3))
    err_mm = np.linalg.norm(back - glove.p_rest_m, axis=1) * 1e3
    assert err_mm.max() < 0.5


def test_pdf_pages_text_and_geometry(glove, tmp_path):
    from pdfminer.high_level import extract_pages
    from pdfminer.layout import LTCurve, LTTextContainer

    out = tmp_path / "pattern.pdf"
    summary = write_pattern(glove, out, paper="a4", mirror=True)
    pages = list(extract_pages(out))
    assert len(pages) == summary["pages"] >= 2
    text, dots, bars = "", 0, []
    r_pt = glove.dot_radius_m * 1e3 * PT_PER_MM
    for page in pages:
        assert sorted((page.width, page.height)) == pytest.approx(
            [v * PT_PER_MM for v in PAPERS["a4"]], abs=0.5
        )
        for el in page:
            if isinstance(el, LTTextContainer):
                text += el.get_text()
            elif isinstance(el, LTCurve):
                if abs(el.width - 2 * r_pt) < 0.1 and abs(el.height - 2 * r_pt) < 0.1:
                    dots += 1
                elif el.height < 0.1 and abs(el.width - SCALE_BAR_MM * PT_PER_MM) < 0.05:
                    bars.append(el.width / PT_PER_MM)
    # every glove dot plus an 11-colour key on each page
    assert dots == len(glove) + 11 * len(pages)
    assert len(bars) == len(pages)
    for word in ("palm", "back of the hand", "thumb", "little", "mirrored", "50 mm", "DIP"):
        assert word in text


def test_cli_print_and_its_errors(tmp_path, capsys):
    small = save_glove(generate_glove(n_dots=120, seed=4), tmp_path / "small.json")
    out = tmp_path / "p.svg"
    assert main(["glove", "print", str(small), "--out", str(out), "--paper", "a3"]) == 0
    assert out.is_file() and '"pages": 1' in capsys.readouterr().out
    assert main(["glove", "print", str(small), "--out", str(tmp_path / "p.txt")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dotglove: error: ") and err.count("\n") == 1
