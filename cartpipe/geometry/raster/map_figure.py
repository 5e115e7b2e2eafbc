"""The page of a field map: views side by side with scale bars, a colour bar and a no-value legend.

Laid out in points (1/72 inch) as a :class:`~cartpipe.geometry.raster.figure.Figure`,
under a two-line title. Views drawn at one scale share one scale bar (a round length,
:func:`scale_bar_mm`); the colour bar ends in an arrow at each end of the range that
clips values (matplotlib's ``extend``).
"""

from __future__ import annotations

import math

import numpy as np

from cartpipe.geometry.raster.field_map import NO_VALUE_RGB
from cartpipe.geometry.raster.figure import Figure, nice_ticks, text_width, tick_labels

# Layout, in points (1/72 inch).
MARGIN = 8.0
GAP = 8.0
TITLE_SIZE, SUBTITLE_SIZE, LABEL_SIZE, TICK_SIZE = 9.0, 8.0, 8.0, 7.0
BAR_WIDTH = 9.0
# Room for text measured in one font and shown in another (SVG viewers pick their own).
TEXT_ROOM = 1.04


def scale_bar_mm(view_width_mm: float) -> float:
    """A round length (1, 2 or 5 x 10^k mm) of at most a third of the view's width.

    Parameters
    ----------
    view_width_mm : float

    Returns
    -------
    float

    Examples
    --------
    >>> scale_bar_mm(50.0), scale_bar_mm(7.0)
    (10.0, 2.0)
    """
    target = view_width_mm / 3.0
    power = 10.0 ** math.floor(math.log10(target))
    return max(m * power for m in (1, 2, 5) if m * power <= target * (1 + 1e-9))


def map_figure(images, scales, view_labels, *, table, low, high, extend, field_label, title, subtitle,
               no_value, dpi) -> Figure:
    """Lay out views side by side with a scale bar, a colour bar and a legend, under a two-line title.

    Parameters
    ----------
    images : list of (h, w, 3) uint8 ndarray
    scales : list of float
        Pixels per mm of each image (all equal: one scale bar, else one per view).
    view_labels : list of str
        Shown above each view ("" for none).
    table : (256, 3) uint8 ndarray
    low, high : float
    extend : {"neither", "min", "max", "both"}
        Ends of the colour bar drawn as arrows (values beyond them are clipped).
    field_label, title, subtitle : str
    no_value : str
        Legend text for the grey no-value areas ("": the map has none, no legend entry).
    dpi : int
        Pixels per inch of the images, which fixes their size on the page.

    Returns
    -------
    Figure

    Examples
    --------
    >>> table = np.zeros((256, 3), np.uint8)
    >>> page = map_figure([np.zeros((100, 200, 3), np.uint8)], [10.0], [""], table=table, low=0.0, high=2.0,
    ...                   extend="max", field_label="thickness (mm)", title="knee", subtitle="median 1 mm",
    ...                   no_value="", dpi=72)
    >>> page.width > 200 and page.height > 100
    True
    """
    point = 72.0 / dpi
    figure = Figure(0.0, 0.0)
    top = MARGIN + TITLE_SIZE + SUBTITLE_SIZE * 1.4 + 6.0
    if any(view_labels):
        top += LABEL_SIZE * 1.4
    x = MARGIN
    view_height = max(image.shape[0] for image in images) * point
    bottom = top + view_height
    # Views at one scale share one scale bar, under the first.
    shared = np.allclose(scales, scales[0], rtol=1e-9)
    for index, (image, scale, label) in enumerate(zip(images, scales, view_labels)):
        width, height = image.shape[1] * point, image.shape[0] * point
        y = top + (view_height - height) / 2
        figure.image(x, y, width, height, image)
        if label:
            figure.text(x + width / 2, top - 4.0, label, LABEL_SIZE, anchor="middle")
        if shared and index:
            x += width + GAP
            continue
        length_mm = scale_bar_mm(image.shape[1] / scale)
        bar = length_mm * scale * point
        bar_y = top + view_height + 6.0
        figure.line(x + 2, bar_y, x + 2 + bar, bar_y, line_width=1.0)
        for end in (x + 2, x + 2 + bar):
            figure.line(end, bar_y - 2.0, end, bar_y + 2.0, line_width=0.6)
        figure.text(x + 2 + bar / 2, bar_y + 3.0 + TICK_SIZE, f"{length_mm:g} mm", TICK_SIZE, anchor="middle")
        bottom = max(bottom, bar_y + 4.0 + TICK_SIZE * 1.3)
        x += width + GAP
    # Colour bar: as tall as the views less room for the arrows and the legend.
    arrow = BAR_WIDTH * 1.2
    legend_room = (BAR_WIDTH + 8.0) if no_value else 0.0
    bar_x = x + 6.0
    bar_top = top + arrow
    bar_height = max(view_height - 2 * arrow - legend_room, 40.0)
    bar_bottom = bar_top + bar_height
    gradient = table[::-1][:, None, :]
    figure.image(bar_x, bar_top, BAR_WIDTH, bar_height, gradient)
    outline = [(bar_x, bar_top), (bar_x, bar_bottom)]
    if extend in ("min", "both"):
        apex = (bar_x + BAR_WIDTH / 2, bar_bottom + arrow)
        figure.polygon([(bar_x, bar_bottom), apex, (bar_x + BAR_WIDTH, bar_bottom)], fill=tuple(map(int, table[0])))
        outline.append(apex)
    outline.append((bar_x + BAR_WIDTH, bar_bottom))
    outline.append((bar_x + BAR_WIDTH, bar_top))
    if extend in ("max", "both"):
        apex = (bar_x + BAR_WIDTH / 2, bar_top - arrow)
        figure.polygon([(bar_x, bar_top), apex, (bar_x + BAR_WIDTH, bar_top)], fill=tuple(map(int, table[-1])))
        outline.append(apex)
    figure.polygon(outline, stroke=(0, 0, 0), line_width=0.6)
    ticks = nice_ticks(low, high)
    labels = tick_labels(ticks)
    label_x = bar_x + BAR_WIDTH + 2.5 + 2.0
    for tick, label in zip(ticks, labels):
        y = bar_bottom - (tick - low) / (high - low) * bar_height
        figure.line(bar_x + BAR_WIDTH, y, bar_x + BAR_WIDTH + 2.5, y, line_width=0.6)
        figure.text(label_x, y + TICK_SIZE * 0.36, label, TICK_SIZE)
    widest_tick = max(text_width(label, TICK_SIZE) for label in labels) * TEXT_ROOM
    field_x = label_x + widest_tick + 4.0 + LABEL_SIZE * 0.8
    figure.text(field_x, (bar_top + bar_bottom) / 2, field_label, LABEL_SIZE, anchor="middle", rotate=90)
    right = field_x + 2.0
    if no_value:
        legend_y = bar_bottom + (arrow if extend in ("min", "both") else 0.0) + 8.0
        figure.rect(bar_x, legend_y, BAR_WIDTH, BAR_WIDTH, fill=tuple(map(int, NO_VALUE_RGB)), stroke=(0, 0, 0),
                    line_width=0.6)
        figure.text(bar_x + BAR_WIDTH + 4.0, legend_y + BAR_WIDTH * 0.5 + TICK_SIZE * 0.36, no_value, TICK_SIZE)
        right = max(right, bar_x + BAR_WIDTH + 4.0 + text_width(no_value, TICK_SIZE) * TEXT_ROOM)
        bottom = max(bottom, legend_y + BAR_WIDTH + 2.0)
    figure.text(MARGIN, MARGIN + TITLE_SIZE, title, TITLE_SIZE, bold=True)
    figure.text(MARGIN, MARGIN + TITLE_SIZE + SUBTITLE_SIZE * 1.4, subtitle, SUBTITLE_SIZE)
    title_right = MARGIN + TEXT_ROOM * max(text_width(title, TITLE_SIZE, bold=True),
                                            text_width(subtitle, SUBTITLE_SIZE))
    figure.width = max(right, title_right) + MARGIN
    figure.height = bottom + MARGIN
    return figure
