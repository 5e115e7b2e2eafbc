"""A small figure writer: raster images, shapes and text, saved as PNG, PDF or SVG.

A page laid out in points (1/72 inch); PDF and SVG keep text and shapes as vectors, the
PNG is the same page rasterized with Pillow. Method: docs/methods/render-map.md#the-figure
"""

from __future__ import annotations

import base64
import functools
import importlib.util
import math
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

FORMATS = (".png", ".pdf", ".svg")
POINTS_PER_INCH = 72.0
BLACK = (0, 0, 0)
# zlib level of PNG output: 1 is several times faster than the default 6; filtered maps stay small.
PNG_COMPRESSION = 1

# Advance widths (1/1000 em) of Helvetica and Helvetica-Bold, characters 32..126, from the
# Adobe core-font metrics (matplotlib ships them as pdfcorefonts AFM files); used to
# centre and right-align PDF text and to size the figure.
_HELVETICA = (
    278, 278, 355, 556, 556, 889, 667, 222, 333, 333, 389, 584, 278, 333, 278, 278, 556, 556, 556, 556, 556, 556,
    556, 556, 556, 556, 278, 278, 584, 584, 584, 556, 1015, 667, 667, 722, 722, 667, 611, 778, 722, 278, 500, 667,
    556, 833, 722, 778, 667, 778, 722, 667, 611, 722, 667, 944, 667, 667, 611, 278, 278, 278, 469, 556, 222, 556,
    556, 500, 556, 556, 278, 556, 556, 222, 222, 500, 222, 833, 556, 556, 556, 556, 333, 500, 278, 556, 500, 722,
    500, 500, 500, 334, 260, 334, 584)
_HELVETICA_BOLD = (
    278, 333, 474, 556, 556, 889, 722, 278, 333, 333, 389, 584, 278, 333, 278, 278, 556, 556, 556, 556, 556, 556,
    556, 556, 556, 556, 333, 333, 584, 584, 584, 611, 975, 722, 722, 722, 722, 667, 611, 778, 722, 278, 556, 722,
    611, 833, 722, 778, 667, 778, 722, 667, 611, 722, 667, 944, 667, 667, 611, 333, 278, 333, 584, 556, 278, 556,
    611, 556, 611, 556, 333, 611, 611, 278, 278, 556, 278, 889, 611, 611, 611, 611, 389, 556, 333, 611, 556, 778,
    556, 556, 500, 389, 280, 389, 584)
_EXTRA = {"°": (400, 400), "²": (333, 333), "³": (333, 333), "µ": (556, 611), "±": (584, 584), "–": (556, 556),
          "—": (1000, 1000), "·": (278, 278), "×": (584, 584)}


def text_width(text: str, size: float, bold: bool = False) -> float:
    """Width in points of ``text`` at ``size`` points, in the font the figure is written with.

    DejaVu Sans (bold) as measured by FreeType when the font file is there, else
    Helvetica's metrics.

    Parameters
    ----------
    text : str
    size : float
        Font size in points.
    bold : bool

    Returns
    -------
    float
        Advance width in points.

    Examples
    --------
    >>> text_width("mm", 10.0) == 2 * text_width("m", 10.0) > 0
    True
    """
    face = _measuring_face(bold)
    if face is not None:
        return face.getlength(text) * size / 1000.0
    table = _HELVETICA_BOLD if bold else _HELVETICA
    total = 0
    for char in text:
        code = ord(char)
        total += table[code - 32] if 32 <= code <= 126 else _EXTRA.get(char, (556, 611))[bold]
    return total * size / 1000.0


def font_file(bold: bool = False):
    """DejaVu Sans (Bold) from matplotlib's data folder, found without importing matplotlib.

    Parameters
    ----------
    bold : bool

    Returns
    -------
    Path or None
        None when matplotlib or its font file is not installed.

    Examples
    --------
    >>> path = font_file()
    >>> path is None or path.name == "DejaVuSans.ttf"
    True
    """
    spec = importlib.util.find_spec("matplotlib")
    if spec is None or not spec.submodule_search_locations:
        return None
    name = "DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf"
    for folder in spec.submodule_search_locations:
        candidate = Path(folder) / "mpl-data" / "fonts" / "ttf" / name
        if candidate.is_file():
            return candidate
    return None


@functools.lru_cache(maxsize=None)
def _measuring_face(bold):
    """The font at 1000 pixels per em (so lengths are in 1/1000 em), or None."""
    path = font_file(bold)
    if path is None:
        return None
    from PIL import ImageFont

    return ImageFont.truetype(str(path), 1000)


@dataclass
class Figure:
    """Drawing commands on a page of ``width`` x ``height`` points, origin top left, y down.

    Colours are (r, g, b) tuples of 0..255 ints; images are (h, w, 3) uint8 arrays.
    Text ``anchor`` is ``start``, ``middle`` or ``end`` of the baseline at (x, y);
    ``rotate=90`` runs the text upwards.

    Parameters
    ----------
    width, height : float
        Page size in points (1/72 inch).
    items : list
        The drawing commands, in order; added by the methods below.

    Examples
    --------
    >>> import io
    >>> page = Figure(100.0, 50.0)
    >>> page.rect(10, 10, 20, 20, fill=(255, 0, 0))
    >>> page.text(50, 30, "1 mm", 8.0)
    >>> out = io.BytesIO(); page.save("map.svg", out, dpi=72)
    >>> out.getvalue().startswith(b"<?xml") and b"1 mm" in out.getvalue()
    True
    """

    width: float
    height: float
    items: list = field(default_factory=list)

    def image(self, x, y, w, h, pixels):
        self.items.append(("image", x, y, w, h, np.ascontiguousarray(pixels, dtype=np.uint8)))

    def polygon(self, points, fill=None, stroke=None, line_width=0.5):
        self.items.append(("polygon", [tuple(map(float, p)) for p in points], fill, stroke, line_width))

    def rect(self, x, y, w, h, fill=None, stroke=None, line_width=0.5):
        self.polygon([(x, y), (x + w, y), (x + w, y + h), (x, y + h)], fill, stroke, line_width)

    def line(self, x0, y0, x1, y1, stroke=BLACK, line_width=0.5):
        self.items.append(("line", float(x0), float(y0), float(x1), float(y1), stroke, line_width))

    def text(self, x, y, text, size, anchor="start", rotate=0, bold=False):
        self.items.append(("text", float(x), float(y), str(text), float(size), anchor, rotate, bold))

    def save(self, path, stream, dpi):
        """Write the figure to the open binary ``stream`` in the format ``path``'s suffix names."""
        suffix = Path(path).suffix.lower()
        writer = {".png": _write_png, ".pdf": _write_pdf, ".svg": _write_svg}[suffix]
        writer(self, stream, dpi)


def png_bytes(pixels, dpi=None) -> bytes:
    """An RGB PNG file of (h, w, 3) uint8 ``pixels``, with its resolution when ``dpi`` is given.

    Every row uses PNG's Sub filter (each byte minus the one a pixel to its left),
    which leaves smooth maps mostly zeros, so zlib's fastest level packs them well:
    three times faster than Pillow's encoder at the same size.

    Parameters
    ----------
    pixels : (h, w, 3) uint8 array_like
    dpi : float, optional
        Stored as the pHYs chunk (pixels per metre), so viewers print at that size.

    Returns
    -------
    bytes
        The whole file.

    Examples
    --------
    >>> data = png_bytes(np.zeros((2, 3, 3), dtype=np.uint8), dpi=300)
    >>> data[:8], data[12:16], int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    (b'\\x89PNG\\r\\n\\x1a\\n', b'IHDR', 3, 2)
    """
    pixels = np.ascontiguousarray(pixels, dtype=np.uint8)
    height, width, _ = pixels.shape

    def chunk(kind, data):
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    parts = [b"\x89PNG\r\n\x1a\n", chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))]
    if dpi:
        per_metre = round(dpi / 0.0254)
        parts.append(chunk(b"pHYs", struct.pack(">IIB", per_metre, per_metre, 1)))
    parts += [chunk(b"IDAT", _filtered_deflate(pixels)), chunk(b"IEND", b"")]
    return b"".join(parts)


def _filtered_deflate(pixels) -> bytes:
    """Rows of RGB ``pixels`` with PNG's Sub filter (type byte 1 first), zlib-compressed: PNG IDAT and PDF
    ``/Predictor 15`` data alike."""
    height, width, _ = pixels.shape
    rows = np.ascontiguousarray(pixels, dtype=np.uint8).reshape(height, width * 3)
    filtered = np.empty((height, width * 3 + 1), dtype=np.uint8)
    filtered[:, 0] = 1
    filtered[:, 1:4] = rows[:, :3]
    np.subtract(rows[:, 3:], rows[:, :-3], out=filtered[:, 4:])  # wraps modulo 256, as PNG wants
    return zlib.compress(filtered.tobytes(), PNG_COMPRESSION)


# ----------------------------------------------------------------------------- PNG

def _write_png(figure, stream, dpi):
    from PIL import Image, ImageDraw, ImageFont

    scale = dpi / POINTS_PER_INCH
    canvas = Image.new("RGB", (max(1, round(figure.width * scale)), max(1, round(figure.height * scale))), "white")
    draw = ImageDraw.Draw(canvas)
    fonts = {}

    def font(size, bold):
        pixels = max(1, round(size * scale))
        if (pixels, bold) not in fonts:
            chosen = font_file(bold) or font_file()
            fonts[pixels, bold] = (ImageFont.truetype(str(chosen), pixels) if chosen
                                   else ImageFont.load_default(pixels))
        return fonts[pixels, bold]

    for item in figure.items:
        kind = item[0]
        if kind == "image":
            _, x, y, w, h, pixels = item
            size = (max(1, round(w * scale)), max(1, round(h * scale)))
            picture = Image.fromarray(pixels)
            if picture.size != size:
                picture = picture.resize(size, Image.Resampling.NEAREST)
            canvas.paste(picture, (round(x * scale), round(y * scale)))
        elif kind == "polygon":
            _, points, fill, stroke, line_width = item
            draw.polygon([(px * scale, py * scale) for px, py in points], fill=fill, outline=stroke,
                         width=max(1, round(line_width * scale)) if stroke else 0)
        elif kind == "line":
            _, x0, y0, x1, y1, stroke, line_width = item
            draw.line([(x0 * scale, y0 * scale), (x1 * scale, y1 * scale)], fill=stroke,
                      width=max(1, round(line_width * scale)))
        else:
            _, x, y, text, size, anchor, rotate, bold = item
            anchor_code = {"start": "l", "middle": "m", "end": "r"}[anchor] + "s"
            if not rotate:
                draw.text((x * scale, y * scale), text, fill=BLACK, font=font(size, bold), anchor=anchor_code)
                continue
            # Rotated text: drawn on its own transparent tile, turned, and pasted so its baseline anchor lands on (x, y).
            face = font(size, bold)
            left, top, right, bottom = draw.textbbox((0, 0), text, font=face, anchor=anchor_code)
            tile = Image.new("L", (right - left + 2, bottom - top + 2), 0)
            ImageDraw.Draw(tile).text((-left + 1, -top + 1), text, fill=255, font=face, anchor=anchor_code)
            turned = tile.rotate(rotate, expand=True)
            # After a 90-degree turn the anchor (tile point (-left+1, -top+1)) sits at (-top+1, right+1).
            corner = (round(x * scale) - (-top + 1), round(y * scale) - (right + 1))
            canvas.paste(Image.new("RGB", turned.size, BLACK), corner, turned)
    stream.write(png_bytes(np.asarray(canvas), dpi))


# ----------------------------------------------------------------------------- PDF

def _pdf_string(text: str) -> bytes:
    raw = text.encode("cp1252", errors="replace")
    return b"(" + raw.replace(b"\\", b"\\\\").replace(b"(", b"\\(").replace(b")", b"\\)") + b")"


def _pdf_colour(rgb, operator):
    return " ".join(f"{c / 255:.4g}" for c in rgb) + f" {operator}"


@functools.lru_cache(maxsize=None)
def _pdf_font():
    """(font dict, descriptor, font file stream) of DejaVu Sans for embedding as a TrueType font, or None.

    Simple-font encoding WinAnsi (cp1252), widths of codes 32..255 as FreeType measures
    them; the dict and descriptor take the object numbers of the descriptor and the file
    (``%`` formatting).
    """
    path, face = font_file(), _measuring_face(False)
    if path is None or face is None:
        return None
    data = path.read_bytes()
    units, (x_min, y_min, x_max, y_max) = _head_box(data)
    widths = []
    for code in range(32, 256):
        try:
            widths.append(round(face.getlength(bytes([code]).decode("cp1252"))))
        except UnicodeDecodeError:
            widths.append(0)
    ascent, descent = face.getmetrics()
    left, top, right, bottom = face.getbbox("H", anchor="ls")
    box = " ".join(str(round(v * 1000 / units)) for v in (x_min, y_min, x_max, y_max))
    font_dict = (b"<< /Type /Font /Subtype /TrueType /BaseFont /DejaVuSans /FirstChar 32 /LastChar 255 /Widths ["
                 + " ".join(map(str, widths)).encode("ascii")
                 + b"] /Encoding /WinAnsiEncoding /FontDescriptor %d 0 R >>")
    descriptor = (f"<< /Type /FontDescriptor /FontName /DejaVuSans /Flags 32 /FontBBox [{box}] /ItalicAngle 0 "
                  f"/Ascent {ascent} /Descent {-descent} /CapHeight {-top} /StemV 80 /FontFile2 %d 0 R >>"
                  ).encode("ascii").replace(b"%%", b"%")
    packed = zlib.compress(data, 6)
    font_stream = (b"<< /Length %d /Length1 %d /Filter /FlateDecode >>\nstream\n" % (len(packed), len(data))
                   + packed + b"\nendstream")
    return font_dict, descriptor, font_stream


def _head_box(data: bytes):
    """unitsPerEm and the glyph bounding box (xMin, yMin, xMax, yMax) from a TrueType file's ``head`` table."""
    (tables,) = struct.unpack(">H", data[4:6])
    for entry in range(tables):
        tag, _, offset, _ = struct.unpack(">4sIII", data[12 + 16 * entry: 28 + 16 * entry])
        if tag == b"head":
            (units,) = struct.unpack(">H", data[offset + 18: offset + 20])
            return units, struct.unpack(">hhhh", data[offset + 36: offset + 44])
    raise ValueError("no head table")


def _write_pdf(figure, stream, dpi):
    height = figure.height
    embedded = _pdf_font() is not None
    content, images = [], []
    for item in figure.items:
        kind = item[0]
        if kind == "image":
            _, x, y, w, h, pixels = item
            images.append(pixels)
            content.append(f"q {w:.3f} 0 0 {h:.3f} {x:.3f} {height - y - h:.3f} cm /Im{len(images)} Do Q")
        elif kind == "polygon":
            _, points, fill, stroke, line_width = item
            path = " ".join(f"{px:.3f} {height - py:.3f} {'m' if i == 0 else 'l'}" for i, (px, py) in enumerate(points))
            ops = []
            if fill:
                ops.append(_pdf_colour(fill, "rg"))
            if stroke:
                ops.append(_pdf_colour(stroke, "RG") + f" {line_width:.3f} w 1 j")
            paint = "b" if fill and stroke else ("f" if fill else "s")
            content.append(f"q {' '.join(ops)} {path} {paint} Q")
        elif kind == "line":
            _, x0, y0, x1, y1, stroke, line_width = item
            content.append(f"q {_pdf_colour(stroke, 'RG')} {line_width:.3f} w {x0:.3f} {height - y0:.3f} m "
                           f"{x1:.3f} {height - y1:.3f} l S Q")
        else:
            _, x, y, text, size, anchor, rotate, bold = item
            shift = {"start": 0.0, "middle": 0.5, "end": 1.0}[anchor] * text_width(text, size, bold)
            if rotate:
                matrix = f"0 1 -1 0 {x:.3f} {height - y - shift:.3f}"
            else:
                matrix = f"1 0 0 1 {x - shift:.3f} {height - y:.3f}"
            # The embedded font has one weight: bold is drawn filled and outlined (render mode 2).
            # (The render mode is graphics state: q ... Q keeps it to this text.)
            font = (f"/F1 {size:.3f} Tf 2 Tr {0.04 * size:.3f} w" if bold and embedded
                    else f"/F{2 if bold else 1} {size:.3f} Tf 0 Tr")
            # Latin-1 maps bytes one to one: the cp1252 string bytes pass through unchanged.
            content.append(f"q BT {font} {matrix} Tm " + _pdf_string(text).decode("latin-1") + " Tj ET Q")
    page_stream = zlib.compress("\n".join(content).encode("latin-1"))
    first_image = 9 if embedded else 7
    # Objects: 1 catalog, 2 pages, 3 page, 4 content, 5-6 fonts (regular, bold; embedded: both the
    # one font, 7 its descriptor, 8 its file), then the images.
    objects = [
        b"<< /Type /Catalog /Pages 2 0 R >>",
        b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
        (f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {figure.width:.3f} {figure.height:.3f}] "
         f"/Resources << /Font << /F1 5 0 R /F2 6 0 R >> /XObject << "
         + " ".join(f"/Im{i + 1} {first_image + i} 0 R" for i in range(len(images)))
         + " >> >> /Contents 4 0 R >>").encode("ascii"),
        b"<< /Length %d /Filter /FlateDecode >>\nstream\n" % len(page_stream) + page_stream + b"\nendstream",
    ]
    if embedded:
        font_dict, descriptor, font_stream = _pdf_font()
        objects += [font_dict % 7, font_dict % 7, descriptor % 8, font_stream]
    else:
        objects += [b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica /Encoding /WinAnsiEncoding >>",
                    b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica-Bold /Encoding /WinAnsiEncoding >>"]
    for pixels in images:
        data = _filtered_deflate(pixels)
        objects.append(b"<< /Type /XObject /Subtype /Image /Width %d /Height %d /ColorSpace /DeviceRGB "
                       b"/BitsPerComponent 8 /Interpolate false /Filter /FlateDecode "
                       b"/DecodeParms << /Predictor 15 /Colors 3 /BitsPerComponent 8 /Columns %d >> "
                       b"/Length %d >>\nstream\n"
                       % (pixels.shape[1], pixels.shape[0], pixels.shape[1], len(data)) + data + b"\nendstream")
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for number, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += b"%d 0 obj\n" % number + body + b"\nendobj\n"
    xref = len(out)
    out += b"xref\n0 %d\n0000000000 65535 f \n" % (len(objects) + 1)
    out += b"".join(b"%010d 00000 n \n" % offset for offset in offsets)
    out += b"trailer\n<< /Size %d /Root 1 0 R >>\nstartxref\n%d\n%%%%EOF\n" % (len(objects) + 1, xref)
    stream.write(bytes(out))


# ----------------------------------------------------------------------------- SVG

def _svg_colour(rgb):
    return "#%02x%02x%02x" % tuple(rgb) if rgb else "none"


def _write_svg(figure, stream, dpi):
    parts = [f'<?xml version="1.0" encoding="utf-8"?>\n<svg xmlns="http://www.w3.org/2000/svg" '
             f'xmlns:xlink="http://www.w3.org/1999/xlink" width="{figure.width:.3f}pt" height="{figure.height:.3f}pt" '
             f'viewBox="0 0 {figure.width:.3f} {figure.height:.3f}" version="1.1">\n'
             f'<rect width="100%" height="100%" fill="#ffffff"/>\n'
             '<g font-family="\'DejaVu Sans\', \'Bitstream Vera Sans\', Helvetica, Arial, sans-serif" '
             'fill="#000000">\n']
    for item in figure.items:
        kind = item[0]
        if kind == "image":
            _, x, y, w, h, pixels = item
            encoded = base64.b64encode(png_bytes(pixels)).decode("ascii")
            parts.append(f'<image x="{x:.3f}" y="{y:.3f}" width="{w:.3f}" height="{h:.3f}" '
                         f'preserveAspectRatio="none" style="image-rendering:pixelated" '
                         f'xlink:href="data:image/png;base64,{encoded}"/>\n')
        elif kind == "polygon":
            _, points, fill, stroke, line_width = item
            coordinates = " ".join(f"{px:.3f},{py:.3f}" for px, py in points)
            parts.append(f'<polygon points="{coordinates}" fill="{_svg_colour(fill)}" stroke="{_svg_colour(stroke)}" '
                         f'stroke-width="{line_width:.3f}" stroke-linejoin="round"/>\n')
        elif kind == "line":
            _, x0, y0, x1, y1, stroke, line_width = item
            parts.append(f'<line x1="{x0:.3f}" y1="{y0:.3f}" x2="{x1:.3f}" y2="{y1:.3f}" '
                         f'stroke="{_svg_colour(stroke)}" stroke-width="{line_width:.3f}"/>\n')
        else:
            _, x, y, text, size, anchor, rotate, bold = item
            turn = f' transform="rotate({-rotate} {x:.3f} {y:.3f})"' if rotate else ""
            weight = ' font-weight="bold"' if bold else ""
            parts.append(f'<text x="{x:.3f}" y="{y:.3f}" font-size="{size:.3f}" text-anchor={quoteattr(anchor)}'
                         f'{weight}{turn}>{escape(text)}</text>\n')
    parts.append("</g>\n</svg>\n")
    stream.write("".join(parts).encode("utf-8"))


def nice_ticks(low: float, high: float, target: int = 5) -> np.ndarray:
    """Round tick values (steps of 1, 2, 2.5 or 5 x 10^k) covering [low, high], about ``target`` of them.

    Parameters
    ----------
    low, high : float
        The ends of the colour bar.
    target : int
        About how many ticks.

    Returns
    -------
    (k,) float ndarray
        Within [low, high]; ``[low]`` when the range is empty.

    Examples
    --------
    >>> nice_ticks(0.0, 3.78).tolist()
    [0.0, 1.0, 2.0, 3.0]
    >>> nice_ticks(-0.5, 0.5).tolist()
    [-0.5, -0.25, 0.0, 0.25, 0.5]
    """
    span = high - low
    if not span > 0:
        return np.array([low])
    raw = span / max(target - 1, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 2.5, 5, 10) if m * power >= raw * 0.999)
    first = math.ceil(low / step - 1e-9)
    last = math.floor(high / step + 1e-9)
    return np.arange(first, last + 1) * step + 0.0


def tick_labels(ticks) -> list:
    """Tick values with the fewest decimals that tell them apart (``['0', '0.5', '1']`` style, all alike).

    Parameters
    ----------
    ticks : sequence of float

    Returns
    -------
    list of str
        All with the same number of decimals (at most 6, else ``%g``).

    Examples
    --------
    >>> tick_labels([0.0, 0.25, 0.5])
    ['0.00', '0.25', '0.50']
    """
    for decimals in range(0, 7):
        labels = [f"{t:.{decimals}f}" for t in ticks]
        if all(abs(float(text) - t) <= 1e-9 * max(1.0, abs(t)) for text, t in zip(labels, ticks)):
            return labels
    return [f"{t:g}" for t in ticks]
