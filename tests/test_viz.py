"""Colour bars say where they clip; pictures are written."""

import numpy as np

from deepv2cd.viz import colour_bar_label, save_colormap_png


def test_a_clipped_colour_bar_says_so_with_the_true_maximum(tmp_path):
    depth = np.linspace(1.0, 20.0, 400).reshape(20, 20)
    depth[0, 0] = 80.0  # one far pixel above the 95th percentile
    text = colour_bar_label("depth [m]", depth)
    p95 = np.percentile(depth, 95)
    assert text == f"depth [m] (clipped at p95 = {p95:.3g}; max 80)"
    # an explicit range that holds every value, or no values above it: the plain label
    assert colour_bar_label("depth [m]", depth, vmax=80.0) == "depth [m]"
    assert colour_bar_label("depth [m]", np.ones((4, 4))) == "depth [m]"
    # invalid pixels do not count
    valid = np.ones_like(depth, bool)
    valid[0, 0] = False
    assert colour_bar_label("depth [m]", depth, valid=valid).startswith("depth [m] (clipped at p95 = ")
    assert colour_bar_label("depth [m]", depth, valid=valid).endswith("max 20)")
    save_colormap_png(tmp_path / "d.png", depth, "depth [m]")
    assert (tmp_path / "d.png").stat().st_size > 1000


def test_colour_bar_labels_stay_legible_in_the_page_thumbnails():
    from deepv2cd import viz
    from deepv2cd.io.page import Section

    shown = Section.__dataclass_fields__["width"].default  # px, the page's image width
    assert viz.displayed_text_px(viz.BAR_LABEL_PT, shown) >= 9.0
    assert viz.displayed_text_px(viz.BAR_TICK_PT, shown) >= 9.0
    assert viz.displayed_text_px(8, shown) < 9.0  # the former 8 pt labels were about 7 px high
