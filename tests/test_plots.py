"""The figures of a run (runtime.outputs.results.figures) checked by their layout boxes: every car body drawn, the
uncounted ones marked, the y range over all drawn data, the axes as wide as the figure allows and every legend
inside the figure and clear of the axes it does not belong to."""

import matplotlib
import numpy as np
import pytest

import runtime
from runtime.outputs import results

matplotlib.use("Agg")

DATA = {"train": {"vehicles": ["double_deck_coach", "two_axle_wagon", "double_deck_coach"], "speed_kmh": 200.0,
                  "start": 95.0},
        "track": {"model": "beam", "length": 120.0, "bending_stiffness": 1.33e7, "mass_per_length": 1500.0,
                  "foundation_stiffness": 9.4e7, "damping_ratio": 0.05, "modes": 40},
        "irregularity": {"kind": "harmonic", "amplitude": 0.001, "wavelength": 12.0},
        "solver": {"dt": 1e-3, "duration": 0.3},
        "output": {"probes": [60.0], "window": [60.0, 118.0]}}


@pytest.fixture(scope="module")
def drawn():
    ds = runtime.simulate(DATA)
    figures = dict(results.figures(ds))
    for fig in figures.values():
        fig.canvas.draw()  # the constrained layout is applied at drawing
    yield ds, figures
    import matplotlib.pyplot as plt

    plt.close("all")


def boxes(fig):
    """The figure's pixel box, its axes' boxes and its legends' boxes (figure legends and axes legends)."""
    renderer = fig.canvas.get_renderer()
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend() is not None)]
    return fig.bbox, [ax.get_window_extent(renderer) for ax in fig.axes], [g.get_window_extent(renderer) for g in legends]


def inside(inner, outer, tol=1.0):
    return inner.x0 >= outer.x0 - tol and inner.x1 <= outer.x1 + tol and inner.y0 >= outer.y0 - tol and \
        inner.y1 <= outer.y1 + tol


def test_every_car_body_is_drawn_within_the_y_range_and_the_uncounted_marked(drawn):
    ds, figures = drawn
    counted = ds.in_window_carbody.values.any(axis=0)
    assert counted.any() and not counted.all()  # the last coach never has all its wheels inside the window
    ax, = figures["carbody_acceleration"].axes
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert len(lines) == ds.sizes["carbody"]
    low, high = ax.get_ylim()
    for body, yes in zip(ds.carbody.values, counted):
        label = str(body) if yes else f"{body} (not counted)"
        line = lines[label]
        assert line.get_linestyle() == ("-" if yes else ":")
        y = np.asarray(line.get_ydata())
        assert low <= y.min() and y.max() <= high, label  # nothing clipped


@pytest.mark.parametrize("name", ["carbody_acceleration", "wheel_load", "wheel_unloading_rate", "rail_deflection"])
def test_legends_do_not_squeeze_the_axes_or_leave_the_figure(drawn, name):
    _, figures = drawn
    fig = figures[name]
    page, axes, legends = boxes(fig)
    assert legends
    for box in axes:
        assert box.width >= 0.8 * page.width  # the axes fill the figure's width (no legend beside them)
    for legend in legends:
        assert inside(legend, page)
    for ax, box in zip(fig.axes, axes):
        own = ax.get_legend()
        if own is not None:
            assert inside(own.get_window_extent(fig.canvas.get_renderer()), box)  # a panel's legend within its panel
    for legend in fig.legends:  # a figure legend below the axes, over none of them
        assert all(legend.get_window_extent().y1 <= box.y0 + 1.0 for box in axes)


def test_a_long_run_says_which_samples_it_draws():
    assert [results.ordinal(n) for n in (1, 2, 3, 4, 11, 12, 13, 21, 22, 102, 111)] == \
        ["1st", "2nd", "3rd", "4th", "11th", "12th", "13th", "21st", "22nd", "102nd", "111th"]
