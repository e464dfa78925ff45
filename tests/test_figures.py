"""What the figures draw, read back from the matplotlib Figures: the world, goal and position box of
Fig. 9, Fig. 12's MSE against the run's summary, Fig. 7's three motors, the sweep figures' titles, counts
and empty case."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.patches import Polygon as PolygonPatch
from matplotlib.patches import Rectangle

from twin.calibration.identification import PAPER_K, PAPER_TAU, first_order_step, identify_motor
from twin.experiments import ExperimentConfig, run_experiment
from twin.experiments.sweep import Axis, sweep_figures
from twin.runlog import RunLog, mpc_instants
from twin.viz import figures
from twin.worlds import load_world


def _legend_texts(ax) -> list[str]:
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] + [leg.get_title().get_text()] if leg else []


@pytest.fixture(scope="module")
def lab_run(tmp_path_factory) -> Path:
    """The README's lab task (planned path to the storage station), run to its end."""
    d = tmp_path_factory.mktemp("lab")
    cfg = ExperimentConfig().with_overrides(
        {"world": {"load": "lab"}, "reference.kind": "plan", "reference.goal": [3.2, 3.15, 1.5708]}
    )
    run_experiment(cfg, out=d)
    return d


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory) -> Path:
    """The paper's scenario (no world), 6 s of it."""
    d = tmp_path_factory.mktemp("paper")
    run_experiment(ExperimentConfig().with_overrides({"run.duration": 6.0}), out=d)
    return d


# ------------------------------------------------------------------------------------------ Fig. 9
def test_xy_figure_draws_the_worlds_walls_obstacles_goal_and_box(lab_run):
    scene = figures.scene_of(lab_run)
    assert scene.goal == pytest.approx((3.2, 3.15, 1.5708))
    assert scene.box == ((0.0, 0.0), (4.0, 4.0))  # the lab's bounds, what the MPC was given
    fig = figures.run_figures(RunLog.load(lab_run), scene)[figures.FIG09]
    (ax,) = fig.axes
    world = load_world("lab")
    polys = [p for p in ax.patches if isinstance(p, PolygonPatch)]
    assert len(polys) == len(world.walls) + len(world.obstacles) == 8
    # each footprint drawn where it stands: the patches' vertices are the footprints' corners
    for patch, shape in zip(polys, [*world.walls, *world.obstacles], strict=True):
        want = np.asarray(shape.footprint().exterior.coords)[:, :2]
        assert np.allclose(patch.get_xy()[: len(want)], want, atol=1e-9)
    (box,) = [p for p in ax.patches if isinstance(p, Rectangle) and not p.get_fill()]
    assert (box.get_x(), box.get_y(), box.get_width(), box.get_height()) == (0.0, 0.0, 4.0, 4.0)
    goal = [ln for ln in ax.get_lines() if ln.get_label() == "goal"]
    assert len(goal) == 1 and np.allclose(goal[0].get_xydata(), [[3.2, 3.15]])
    texts = _legend_texts(ax)
    for want in (
        "wall",
        "obstacle",
        "goal",
        "position box (MPC) 4 m × 4 m",
        "reference",
        "truth",
        "start",
    ):
        assert want in texts, (want, texts)
    # the legend sits outside the axes, so it covers no path: its left edge is right of the axes' right edge
    fig.canvas.draw()
    assert ax.get_legend().get_window_extent().x0 > ax.get_window_extent().x1


def test_xy_figure_of_the_paper_scenario_draws_the_5_by_2_m_box_and_no_goal(paper_run):
    scene = figures.scene_of(paper_run)
    assert scene.world is None and scene.goal is None and scene.box == ((0.0, 0.0), (5.0, 2.0))
    fig = figures.xy_figure(RunLog.load(paper_run), scene)
    (ax,) = fig.axes
    (box,) = [p for p in ax.patches if isinstance(p, Rectangle) and not p.get_fill()]
    assert (box.get_width(), box.get_height()) == (5.0, 2.0)
    assert "goal" not in _legend_texts(ax)
    lo, hi = ax.get_xlim(), ax.get_ylim()
    assert lo[0] <= 0.0 and lo[1] >= 5.0 and hi[0] <= 0.0 and hi[1] >= 2.0  # the whole box in view


def test_xy_figure_takes_several_robots_from_a_list(paper_run):
    log = RunLog.load(paper_run)
    fig = figures.xy_figure([("a", log), ("b", log)], figures.scene_of(paper_run))
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert "a: truth" in labels and "b: truth" in labels


# ------------------------------------------------------------------------------------------ Fig. 12
def test_fig12_legend_shows_the_printed_mse_at_the_mpc_instants(paper_run):
    summary = json.loads((paper_run / "summary.json").read_text())
    log = RunLog.load(paper_run)
    fig = figures.run_figures(log, figures.scene_of(paper_run))[figures.FIG12]
    n = len(mpc_instants(float(log["t"][-1]), summary["ts"]))
    assert n == summary["mpc_steps"] + 1 == 13  # 6 s at Ts = 0.5 s, x0 included
    for ax, key, unit in zip(fig.axes, ("x", "y", "theta"), ("m²", "m²", "rad²"), strict=True):
        title = ax.get_legend().get_title().get_text()
        assert f"MSE {summary['mse'][key]:.4e} {unit}" in title, title  # as `twin run` prints it
        assert f"at the {n} MPC instants" in title
        (marks,) = [ln for ln in ax.get_lines() if ln.get_label() == "MPC instants"]
        assert len(marks.get_xdata()) == n
    # the MSE over every sample differs: the figure said the wrong one before
    e = log["x_true"] - log["x_ref"]
    assert f"{np.mean(e**2):.4e}" != f"{summary['mse']['x']:.4e}"


def test_fig12_without_the_mpc_period_says_over_all_samples(paper_run):
    log = RunLog.load(paper_run)
    fig = figures.errors_figure(log, ts=None)
    e = log["x_true"] - log["x_ref"]
    title = fig.axes[0].get_legend().get_title().get_text()
    assert title == f"MSE {np.mean(e**2):.4e} m² over all {len(log)} samples"


# ------------------------------------------------------------------------------------------- Fig. 7
def test_fig07_has_a_panel_per_motor_with_its_fit_and_the_papers_response():
    ident = identify_motor(duration=0.5)
    paper = first_order_step(ident.t, ident.step_rpm, PAPER_K, PAPER_TAU, ident.t_step)
    fig = figures.motor_figure(
        ident.t,
        ident.set_point,
        ident.measured,
        ident.fitted,
        fits=[(f.gain, f.tau) for f in ident.fits],
        paper=(paper, "paper: K = 1, τ = 50 ms"),
    )
    assert len(fig.axes) == 3  # the three motors' traces are identical on the twin: one panel each
    for i, (ax, f) in enumerate(zip(fig.axes, ident.fits, strict=True)):
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        assert np.array_equal(lines[f"measured, motor {i + 1}"].get_ydata(), ident.measured[:, i])
        fit = lines[f"fitted K/(τs+1): K = {f.gain:.3f}, τ = {f.tau * 1e3:.1f} ms"]
        assert np.array_equal(fit.get_ydata(), ident.fitted[:, i])
        ref = lines["paper: K = 1, τ = 50 ms"].get_ydata()
        # the paper's K/(τs+1): 63.2 % of the step one τ after it
        k = int(np.searchsorted(ident.t, ident.t_step + PAPER_TAU))
        dt = ident.t[k] - ident.t_step
        assert ref[k] == pytest.approx(ident.step_rpm * (1 - np.exp(-dt / PAPER_TAU)), rel=1e-12)
    assert "paper: K = 1, τ = 50 ms" in [t.get_text() for t in fig.legends[0].get_texts()]


# ------------------------------------------------------------------------------------------- sweeps
def _rows(violations: list[float]) -> list[dict]:
    return [
        {
            "controller.horizon": h,
            "mse.x": 1e-3 * (1 + i),
            "mse.y": 5e-4,
            "mse.xy": 1e-3 * (1 + i) + 5e-4,
            "constraints.position_violation": v,
            "error": None,
        }
        for i, (h, v) in enumerate(zip((5, 5, 10, 10), violations, strict=True))
    ]


AXES = [Axis("controller.horizon", (5, 10))]


def test_sweep_figures_have_titles_run_counts_and_define_mse_xy():
    figs = sweep_figures(_rows([0.0, 0.0, 0.0, 0.0]), AXES)
    fig = figs["fig_sweep_mse.png"]
    assert "4 runs" in fig.get_suptitle() and "mse.xy" in fig.get_suptitle()
    (ax,) = fig.axes
    assert ax.get_ylabel() == "mse.xy = mse.x + mse.y [m²]"
    assert [t.get_text() for t in ax.get_xticklabels()] == ["5\n(n = 2)", "10\n(n = 2)"]
    assert "MPC instants" in fig._supxlabel.get_text()


def test_sweep_box_figure_says_no_run_left_the_box_instead_of_a_blank_plot():
    fig = sweep_figures(_rows([0.0, 0.0, 0.0, 0.0]), AXES)["fig_sweep_box.png"]
    (ax,) = fig.axes
    assert [t.get_text() for t in ax.texts] == ["no run left the position box\n(0 of 4 runs)"]
    assert not ax.patches  # no bars of height zero


def test_sweep_box_figure_counts_the_runs_that_left_the_box():
    fig = sweep_figures(_rows([0.0, 0.02, 0.0, 0.0]), AXES)["fig_sweep_box.png"]
    (ax,) = fig.axes
    assert [p.get_height() for p in ax.patches] == [50.0, 0.0]
    assert [t.get_text() for t in ax.texts] == ["1 of 2", "0 of 2"]


def test_xy_figure_draws_moving_obstacles_and_other_robots_with_their_paths():
    from twin.worlds import world_from_dict

    world = world_from_dict(
        {
            "world": {
                "name": "movers",
                "bounds": [0, 0, 5, 2],
                "start": [2.4, 1.0, 0.0],
                "moving": [
                    {"shape": "box", "half_size": [0.1, 0.1], "path": [[0.2, 0.2], [0.2, 1.8]], "speed": 0.1}
                ],
                "robots": [
                    {"trajectory": "circle", "options": {"center": [4.6, 1.6], "radius": 0.2, "period": 40.0}}
                ],
            }
        }
    )
    t = np.arange(0, 5.0 + 1e-9, 0.05)
    log = RunLog({"t": t, "x_true": 2.4 + 0.1 * t, "y_true": np.ones_like(t), "theta_true": np.zeros_like(t)})
    (ax,) = figures.xy_figure(log, figures.Scene(world=world)).axes
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    # the obstacle moves 0.1 m/s for 5 s: its path ends 0.5 m up from its first waypoint
    assert np.allclose(lines["moving obstacle's path"].get_xydata()[[0, -1]], [[0.2, 0.2], [0.2, 0.7]])
    assert np.allclose(lines["other robot's path"].get_xydata()[0], world.robots[0].pose(0.0)[:2])
    labels = [p.get_label() for p in ax.patches]
    assert "moving obstacle at t = 0 s" in labels and "other robot at t = 0 s" in labels


def test_time_series_legends_sit_above_the_panels(paper_run):
    """Figs. 10–12 keep their legends out of the plotted area (they covered the traces before)."""
    figs = figures.run_figures(RunLog.load(paper_run), figures.scene_of(paper_run))
    for name in (figures.FIG10, figures.FIG11, figures.FIG12):
        fig = figs[name]
        fig.canvas.draw()
        legends = fig.legends or [ax.get_legend() for ax in fig.axes]
        assert legends and all(leg is not None for leg in legends), name
        for leg in legends:
            box = leg.get_window_extent()
            for ax in fig.axes:
                a = ax.get_window_extent()
                overlap_x = min(box.x1, a.x1) - max(box.x0, a.x0)
                overlap_y = min(box.y1, a.y1) - max(box.y0, a.y0)
                assert overlap_x <= 0 or overlap_y <= 1.0, (name, box, a)
