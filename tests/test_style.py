"""The publication style: deterministic bytes, provenance in the metadata, atomic writes."""

import json

import numpy as np
import pytest
from matplotlib.artist import Artist
from PIL import Image

from servelib.errors import InputError
from servelib.figures import style

PROV = {"inputs_sha256": "0" * 64, "packages": {"numpy": "1", "matplotlib": "2"}, "python": "3.11.0",
        "command": "servelib reproduce"}


def _fig():
    fig, ax = style.figure(width="single", aspect=0.6)
    t = np.linspace(0.0, 1.0, 41)
    for k, c in style.SERVE_COLORS.items():
        ax.plot(t, np.sin(3 * t) + len(k), color=c, label=k, **style.ANGLE_LINESTYLES[7])
    ax.set_xlabel("t / T (1)")
    ax.set_ylabel("torque (N m)")
    ax.legend()
    return fig


def test_bytes_identical_for_identical_figures(tmp_path):
    a = style.save_figure(_fig(), tmp_path / "a", "torque7", mode="paper", provenance=PROV)
    b = style.save_figure(_fig(), tmp_path / "b", "torque7", mode="paper", provenance=PROV)
    assert [p.name for p in a] == ["torque7.pdf", "torque7.png"]
    for pa, pb in zip(a, b):
        assert pa.read_bytes() == pb.read_bytes()


def test_metadata_carries_provenance_and_no_dates(tmp_path):
    pdf, png = style.save_figure(_fig(), tmp_path, "Angle7To10", mode="physics", provenance=PROV)
    raw = pdf.read_bytes()
    assert raw.startswith(b"%PDF")
    assert b"/CreationDate" not in raw and b"/ModDate" not in raw
    assert b"mode=physics" in raw and b"0" * 40 in raw and b"numpy=1" in raw
    im = Image.open(png)
    assert im.text["servelib:mode"] == "physics"
    assert json.loads(im.text["Description"])["inputs_sha256"] == "0" * 64
    assert not any("time" in k.lower() or "date" in k.lower() for k in im.text)
    # 3.5 in x 2.1 in at 200 dpi
    assert im.size == (700, 420)
    assert im.info["dpi"] == pytest.approx((200, 200), abs=0.01)


class _Broken(Artist):
    def draw(self, renderer):
        raise RuntimeError("draw failed")


def test_failed_save_leaves_no_file(tmp_path):
    fig = _fig()
    fig.axes[0].add_artist(_Broken())
    with pytest.raises(RuntimeError):
        style.save_figure(fig, tmp_path, "torque8", mode="paper", provenance=PROV)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kw", [{"label": "tab:joint_angles"}, {"label": "../x"}, {"mode": "fast"}])
def test_bad_arguments_raise(tmp_path, kw):
    args = {"label": "torque9", "mode": "paper"} | kw
    with pytest.raises(InputError):
        style.save_figure(_fig(), tmp_path, args["label"], mode=args["mode"], provenance=PROV)


def test_colours_are_red_green_blue():
    for serve, channel in (("flat", 0), ("slice", 1), ("kick", 2)):
        rgb = np.array(style.SERVE_COLORS_RGB[serve])
        assert rgb.argmax() == channel


def test_legends_above_sit_outside_the_axes():
    """Rows of legends from legends_above lie above the axes' data area, the first row above the last."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.lines import Line2D

    fig, ax = style.figure(width="single", aspect=0.75)
    t = np.linspace(0.0, 1.0, 50)
    ax.plot(t, np.cos(7 * t))
    rows = [([Line2D([], [], color=c) for c in style.SERVE_COLORS.values()], list(style.SERVE_COLORS)),
            ([Line2D([], [], **style.TORQUE_LINESTYLES[p]) for p in ("total", "inertial")], ["a", "b"])]
    top, bottom = style.legends_above(fig, ax, *rows)
    with style.style_context():
        FigureCanvasAgg(fig).draw()
    r = fig.canvas.get_renderer()
    ab, tb, bb = ax.get_window_extent(r), top.get_window_extent(r), bottom.get_window_extent(r)
    assert bb.y0 >= ab.y1 - 0.5 and tb.y0 >= bb.y1 - 0.5
    assert tb.y1 <= fig.bbox.y1 + 0.5
    assert [t.get_text() for t in top.get_texts()] == list(style.SERVE_COLORS)


def _to_unicode_chars(pdf: bytes) -> set:
    """The characters every ToUnicode CMap of ``pdf`` maps a glyph code to (``bfrange`` arrays and
    ``bfchar`` pairs, UTF-16BE hex), read from the file's deflated streams."""
    import re
    import zlib

    chars = set()
    for m in re.finditer(rb"stream\r?\n", pdf):
        try:
            text = zlib.decompressobj().decompress(pdf[m.end():])
        except zlib.error:
            continue
        if b"begincmap" not in text:
            continue
        for hexstr in re.findall(rb"<([0-9a-fA-F]{4,})>", text.split(b"endcodespacerange", 1)[1]):
            if len(hexstr) % 4 == 0:
                chars.update(bytes.fromhex(hexstr.decode()).decode("utf-16-be", "replace"))
    return chars


def test_pdf_text_is_searchable(tmp_path):
    """Every character of the figure's labels, the Greek of a torque included, has a Unicode
    mapping in the PDF (what a viewer's search and copy read), whatever the glyph embedding."""
    fig = _fig()
    fig.axes[0].set_ylabel("torque τ (N m)")
    pdf, _ = style.save_figure(fig, tmp_path, "torque7", mode="paper", provenance=PROV)
    mapped = _to_unicode_chars(pdf.read_bytes())
    assert set("torque τ (N m)" + "t / T (1)" + "flatslicekick") - {" "} <= mapped, mapped


def test_figures_drawn_in_worker_processes_have_the_same_bytes(tmp_path):
    """save_figure inside rendering(pool) of two worker processes writes the same bytes as drawn
    here, and the files exist once the block has ended."""
    from servelib import parallel

    here = style.save_figure(_fig(), tmp_path / "here", "torque7", mode="paper", provenance=PROV)
    with parallel.pool(2) as jobs:
        with style.rendering(jobs):
            there = style.save_figure(_fig(), tmp_path / "there", "torque7", mode="paper", provenance=PROV)
        assert jobs.parallel
    for a, b in zip(here, there):
        assert a.read_bytes() == b.read_bytes()
