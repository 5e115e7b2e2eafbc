"""The render_map kernel: the figure files (PNG, PDF, SVG), their title, legend and scale, and its refusals."""

import re
import sys
import xml.etree.ElementTree as ElementTree

import numpy as np
import pypdf
import pytest
from matplotlib import colormaps
from matplotlib.image import imread

from cartpipe.context import KernelContext
from cartpipe.errors import KernelError
from cartpipe.geometry.vertex_geometry import vertex_areas
from cartpipe.values import Mesh
from cartpipe.geometry.raster.field_map import NO_VALUE_RGB
from cartpipe.kernels.render_map import render_map
from tests.conftest import grid_patch


PARAMS = dict(field="thickness", path="map.png", views=["top"], vmin=None, vmax=None, colormap="viridis",
              unit="mm", size_px=200, dpi=100, weighting="area", title="")


def thickness_patch(n=10):
    patch = grid_patch(n=n)
    values = patch.vertices[:, 0] / 5.0
    values[0] = np.nan
    return patch.with_fields(vertex={"thickness": values})


def test_kernel_writes_a_png_and_colours_the_vertices(tmp_path):
    ctx = KernelContext(step="test", pipeline_dir=tmp_path, staging_dir=tmp_path, quiet=True)
    mesh = thickness_patch()
    values = mesh.vertex_fields["thickness"]
    out = render_map(ctx, mesh, **{**PARAMS, "views": ["auto", "top", "front"], "vmin": 0.0, "vmax": 2.0})
    image = imread(tmp_path / "map.png")
    assert image.shape[0] > 150 and image.shape[1] > 3 * 150
    colors = out.vertex_fields["color"]
    assert colors.dtype == np.uint8 and colors.shape == (mesh.n_vertices, 4)
    assert np.array_equal(colors[0, :3], NO_VALUE_RGB)
    highest = np.argmax(values[1:]) + 1
    assert np.array_equal(colors[highest, :3], np.round(np.array(colormaps["viridis"](1.0)[:3]) * 255))
    # Every vertex has matplotlib's colour for its value.
    cmap = colormaps["viridis"]
    expected = np.round(np.asarray(cmap(np.clip(values[1:] / 2.0, 0, 1)))[:, :3] * 255)
    np.testing.assert_array_equal(colors[1:, :3], expected)
    assert ctx.saved == [tmp_path.joinpath("map.png").relative_to(tmp_path)]
    assert ctx.report["vmin"] == 0.0 and ctx.report["vertices_without_value"] == 1
    assert ctx.report["extend"] == "neither"


def test_the_png_has_the_asked_resolution(tmp_path):
    from PIL import Image

    ctx = KernelContext(step="test", pipeline_dir=tmp_path, staging_dir=tmp_path, quiet=True)
    sizes = {}
    for dpi in (100, 300):
        render_map(ctx, thickness_patch(), **{**PARAMS, "path": f"map{dpi}.png", "dpi": dpi})
        with Image.open(tmp_path / f"map{dpi}.png") as picture:
            assert picture.info["dpi"] == pytest.approx((dpi, dpi), abs=0.01)
            sizes[dpi] = picture.size
    # The view keeps its pixels; text and margins are in points, so they grow with the dpi.
    assert 200 < sizes[100][0] < sizes[300][0] and sizes[300][1] > sizes[100][1]


def test_the_title_names_the_specimen_and_the_reported_area_weighted_median(tmp_path):
    ctx = KernelContext(step="test", pipeline_dir=tmp_path, staging_dir=tmp_path, quiet=True, specimen="P07-femur")
    patch = grid_patch(n=12)
    # Dense on the left, where the values are small: the vertex and area medians differ.
    vertices = patch.vertices.copy()
    vertices[:, 0] = vertices[:, 0] ** 2 / 10.0
    mesh = Mesh.from_arrays(vertices, patch.faces, label="patch")
    values = 0.5 + vertices[:, 0] / 4.0
    values[:5] = np.nan
    mesh = mesh.with_fields(vertex={"thickness": values})
    render_map(ctx, mesh, **{**PARAMS, "path": "map.svg"})
    area = vertex_areas(mesh.vertices, mesh.faces)
    finite = np.isfinite(values)
    order = np.argsort(values[finite])
    v, w = values[finite][order], area[finite][order]
    centre = (np.cumsum(w) - w / 2) / w.sum()
    area_median = float(np.interp(0.5, centre, v))  # computed here, not by cartpipe
    assert abs(area_median - np.nanmedian(values)) > 0.1
    assert ctx.report["median"] == pytest.approx(area_median, rel=1e-12)
    texts = [t.text for t in ElementTree.parse(tmp_path / "map.svg").iter("{http://www.w3.org/2000/svg}text")]
    assert texts[-2] == "P07-femur"
    assert f"area-weighted median {area_median:.3g} mm" in texts[-1]
    assert f"no value ({100 * 5 / mesh.n_vertices:.1f} % of vertices)" in texts
    assert "auto" not in " ".join(texts)


def test_clipped_ranges_get_arrows_and_no_value_a_legend(tmp_path):
    ctx = KernelContext(step="test", pipeline_dir=tmp_path, staging_dir=tmp_path, quiet=True)
    mesh = thickness_patch()
    polygons = {}
    for name, vmin, vmax in (("neither", None, 10.0), ("max", 0.0, 1.0), ("both", 0.5, 1.0)):
        render_map(ctx, mesh, **{**PARAMS, "path": f"{name}.svg", "vmin": vmin, "vmax": vmax})
        assert ctx.report["extend"] == name
        root = ElementTree.parse(tmp_path / f"{name}.svg").getroot()
        polygons[name] = [p.get("points").split() for p in root.iter("{http://www.w3.org/2000/svg}polygon")]
    # The colour bar's outline has 4 corners plus one apex per arrow; arrows are filled triangles.
    outline_corners = {name: max(len(p) for p in found) for name, found in polygons.items()}
    assert outline_corners == {"neither": 4, "max": 5, "both": 6}
    assert sum(len(p) == 3 for p in polygons["both"]) == 2
    # Without NaN there is no legend entry.
    full = mesh.with_fields(vertex={"thickness": np.ones(mesh.n_vertices)})
    render_map(ctx, full, **{**PARAMS, "path": "full.svg"})
    texts = [t.text for t in ElementTree.parse(tmp_path / "full.svg").iter("{http://www.w3.org/2000/svg}text")]
    assert not any(t.startswith("no value") for t in texts)


def test_pdf_is_a_vector_pdf_with_the_text_and_the_views(tmp_path):
    ctx = KernelContext(step="test", pipeline_dir=tmp_path, staging_dir=tmp_path, quiet=True, specimen="knee 3")
    render_map(ctx, thickness_patch(), **{**PARAMS, "path": "map.pdf", "views": ["top", "front"], "dpi": 200})
    data = (tmp_path / "map.pdf").read_bytes()
    assert data.startswith(b"%PDF-") and not data.startswith(b"\x89PNG")
    reader = pypdf.PdfReader(tmp_path / "map.pdf", strict=True)
    assert len(reader.pages) == 1
    page = reader.pages[0]
    text = page.extract_text()
    for words in ("knee 3", "thickness on patch", "thickness (mm)", "no value", "top", "front", "mm"):
        assert words in text, words
    images = list(page.images)
    assert len(images) == 3  # two views and the colour bar
    view = np.asarray(images[0].image)
    assert max(view.shape[:2]) == pytest.approx(200, abs=1)  # size_px, at full resolution
    # Journals want the fonts embedded: the text's font file travels in the PDF.
    from cartpipe.geometry.raster.figure import font_file

    font = page["/Resources"]["/Font"]["/F1"].get_object()
    if font_file() is not None:
        assert font["/Subtype"] == "/TrueType" and "/FontFile2" in font["/FontDescriptor"].get_object()
    else:
        assert font["/BaseFont"] == "/Helvetica"  # one of the fonts every PDF reader has
    # Page size: the views at 200 dpi (in points) plus the colour bar and margins.
    width_pt = float(page.mediabox.width)
    assert width_pt > 2 * 200 * 72 / 200


def test_svg_is_well_formed_and_embeds_the_views_at_one_scale(tmp_path):
    ctx = KernelContext(step="test", pipeline_dir=tmp_path, staging_dir=tmp_path, quiet=True)
    render_map(ctx, thickness_patch(), **{**PARAMS, "path": "map.svg", "views": ["top", "front"]})
    root = ElementTree.parse(tmp_path / "map.svg").getroot()
    assert root.tag == "{http://www.w3.org/2000/svg}svg" and root.get("width").endswith("pt")
    images = list(root.iter("{http://www.w3.org/2000/svg}image"))
    assert len(images) == 3 and all(
        i.get("{http://www.w3.org/1999/xlink}href").startswith("data:image/png;base64,") for i in images)
    # The flat patch seen edge-on (front) is as wide as from the top: the same scale, one scale bar.
    assert float(images[0].get("width")) == pytest.approx(float(images[1].get("width")))
    texts = [t.text for t in root.iter("{http://www.w3.org/2000/svg}text")]
    assert sum(bool(re.fullmatch(r"[0-9.]+ mm", t)) for t in texts) == 1


def test_without_an_output_folder_only_the_colours_are_made(ctx):
    patch = grid_patch(n=3)
    out = render_map(ctx, patch.with_fields(vertex={"thickness": np.ones(patch.n_vertices)}), **PARAMS)
    assert "color" in out.vertex_fields and "figure" not in ctx.report


def test_rendering_does_not_import_matplotlib(tmp_path):
    script = ("import sys, numpy as np\n"
              "from cartpipe.context import KernelContext\n"
              "from cartpipe.kernels.render_map import render_map\n"
              "from tests.conftest import grid_patch\n"
              "p = grid_patch(n=4)\n"
              f"ctx = KernelContext(step='t', pipeline_dir='.', staging_dir={str(tmp_path)!r}, quiet=True)\n"
              "m = p.with_fields(vertex={'thickness': p.vertices[:, 0]})\n"
              f"for path in ('a.png', 'a.pdf', 'a.svg'): render_map(ctx, m, **{{**{PARAMS!r}, 'path': path}})\n"
              "print('matplotlib' in sys.modules)\n")
    import subprocess

    from tests.conftest import REPO
    completed = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=REPO)
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.strip() == "False"


@pytest.mark.parametrize("change, message", [
    ({"views": ["sideways"]}, "unknown view"),
    ({"colormap": "rainbowish"}, "unknown colormap"),
    ({"field": "distance"}, "no vertex field 'distance'"),
    ({"path": "map.jpg"}, "cannot write .jpg"),
])
def test_bad_parameters_are_refused(ctx, change, message):
    patch = grid_patch(n=3)
    with pytest.raises(KernelError, match=message):
        render_map(ctx, patch.with_fields(vertex={"thickness": np.ones(patch.n_vertices)}), **{**PARAMS, **change})


def test_without_matplotlibs_font_file_the_figures_use_helvetica_and_pillows_font(tmp_path, monkeypatch):
    from PIL import Image

    from cartpipe.geometry.raster import figure as _figure

    monkeypatch.setattr(_figure, "font_file", lambda bold=False: None)
    for cached in (_figure._measuring_face, _figure._pdf_font):
        cached.cache_clear()
    try:
        ctx = KernelContext(step="test", pipeline_dir=tmp_path, staging_dir=tmp_path, quiet=True)
        for path in ("map.pdf", "map.png"):
            render_map(ctx, thickness_patch(), **{**PARAMS, "path": path})
        page = pypdf.PdfReader(tmp_path / "map.pdf", strict=True).pages[0]
        assert page["/Resources"]["/Font"]["/F1"].get_object()["/BaseFont"] == "/Helvetica"
        assert "thickness (mm)" in page.extract_text()
        with Image.open(tmp_path / "map.png") as picture:
            assert picture.size[0] > 200
    finally:
        for cached in (_figure._measuring_face, _figure._pdf_font):
            cached.cache_clear()


def test_a_colour_bar_given_upside_down_is_refused_and_one_moved_is_warned_about(tmp_path):
    # vmin 3 and vmax 1 ran with a colour bar from 3 to 4 mm, exit 0 and no word.
    ctx = KernelContext(step="test", pipeline_dir=tmp_path, staging_dir=tmp_path, quiet=True)
    with pytest.raises(KernelError, match=r"vmax \(1\) must be above vmin \(3\)"):
        render_map(ctx, thickness_patch(), **{**PARAMS, "vmin": 3.0, "vmax": 1.0})
    render_map(ctx, thickness_patch(), **{**PARAMS, "vmin": 5.0})  # above the field's 99th percentile (2)
    assert any("so that end was moved" in warning for warning in ctx.warnings)
