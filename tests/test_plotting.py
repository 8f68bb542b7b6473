"""Tests of vsa.plotting: each figure draws the data it is given, labelled from the model's metadata."""
import inspect
import os
import re

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from vsa.core.model import VSAModel
from vsa.core.prediction import prediction_matrices
from vsa.core.slmpc import SLMPC
from vsa.lab.metrics import rmse_deg
from vsa.lab.reference import paper_reference
from vsa.lab.robots import NoWheelVSAModel, VSAArmModel
from vsa.lab.simulate import SimResult, simulate
from vsa.plotting import (
    ch00_introduction,
    ch01_model,
    ch02_linearization,
    ch03_discretization,
    ch04_prediction_qp,
    ch05_increments_constraints,
    ch06_closed_loop,
    ch07_nmpc,
    ch08_reproduction,
    ch10_sampling_time,
    ch11_emulation,
    ch11b_estimation,
    ch12_robustness,
    ch13_second_robot,
    ch14_tuning,
    paper,
)
from vsa.plotting.style import mathtext_symbol, reference_symbol, save_figure


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module")
def vsa_model():
    return VSAModel()


def _run(model, X, U, r=None, **extra):
    """A SimResult of states X, inputs U at 10 ms; the reference the outputs + 0.01 unless given."""
    n = X.shape[0]
    Y = model.output(X)
    return SimResult(t=np.arange(n) * 0.01, x=X, u=U, y=Y, r=Y + 0.01 if r is None else r,
                     compute_time=np.full(n, 1e-3), status=np.array(["optimal"] * n), **extra)


def _ydata(ax):
    return [np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines()]


def _hlines(ax, start=0):
    """The heights of the horizontal lines of ``ax`` from line ``start`` on (the dotted bounds)."""
    return sorted(float(y[0]) for y in _ydata(ax)[start:])


# --- chapter 0: the scheme -------------------------------------------------------------------
def _resolve(dotted):
    import importlib
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(dotted)


def test_fig_scheme_names_code_that_exists_and_runs_in_its_order():
    fig = ch00_introduction.fig_scheme()
    texts = [t.get_text() for t in fig.axes[0].texts]
    joined = " ".join(texts).replace(". ", ".")             # a long name is split at its last dot
    for i, stage in enumerate(ch00_introduction.STAGES):
        assert f"{i + 1}  {stage.title}" in texts
        for name in stage.code:
            assert name in joined and callable(_resolve(name)), name
        assert callable(getattr(SLMPC, stage.method))
    assert all(callable(_resolve(name)) for name in ch00_introduction.PLANT_CODE)
    # stages 1-3 run in this order in build_qp, each calling the first function it names
    src = inspect.getsource(SLMPC.build_qp)
    pos = [src.index(f"self.{s.method}(") for s in ch00_introduction.STAGES[:3]]
    assert pos == sorted(pos)
    for stage in ch00_introduction.STAGES[:3]:
        assert stage.code[0].rsplit(".", 1)[1] + "(" in inspect.getsource(getattr(SLMPC, stage.method))
    solve_src = inspect.getsource(SLMPC.control)
    assert all(name.rsplit(".", 1)[1] + "(" in solve_src for name in ch00_introduction.STAGES[3].code)
    fig = ch00_introduction.fig_scheme(show_code=False, figsize=(8, 5))
    assert "vsa." not in " ".join(t.get_text() for t in fig.axes[0].texts)
    assert tuple(fig.get_size_inches()) == (8.0, 5.0)


# --- chapters 1-5 ----------------------------------------------------------------------------
def test_fig_nee_draws_the_tension_law(vsa_model):
    p = vsa_model.params
    ax_t, ax_k = ch01_model.fig_nee(vsa_model).axes
    d_mm, T1 = ax_t.get_lines()[0].get_data()
    d = d_mm / 1e3
    np.testing.assert_allclose(T1, p.alpha1 * d**2 + p.beta1 * d, rtol=1e-12)
    np.testing.assert_allclose(ax_k.get_lines()[1].get_ydata(), np.where(d > 0, 2 * p.alpha2 * d + p.beta2, 0) / 1e3,
                               rtol=1e-12)                                       # N/mm
    span = ax_t.patches[0]                                                       # the allowed range, mm
    assert (span.get_x(), span.get_x() + span.get_width()) == pytest.approx((1.0, 35.0))


def test_fig_holding_torque_draws_gravity_band_and_equilibria(vsa_model):
    p = vsa_model.params
    ax = ch01_model.fig_holding_torque(vsa_model, psi_deg=[-90.0, -70.0, -45.0, 0.0, 90.0]).axes[0]
    psi, tau = ax.get_lines()[0].get_data()
    gm = p.g * (p.m1_l * p.Lc1_l + p.m1_w * p.Lc1_w)          # typed from the paper
    np.testing.assert_allclose(tau, gm * np.cos(np.deg2rad(psi)), rtol=1e-12)
    def T1(d):
        return p.alpha1 * d**2 + p.beta1 * d

    def T2(d):
        return p.alpha2 * d**2 + p.beta2 * d
    band = ax.patches[0]
    assert band.get_y() + band.get_height() == pytest.approx(p.rho * (T1(0.035) - T2(0.001)))
    assert band.get_y() == pytest.approx(p.rho * (T1(0.001) - T2(0.035)))
    # the springs hold at most ~0.8 N m < gm cos(45 deg) ~ 0.84 N m
    assert set(ax.get_lines()[1].get_xdata()) == {-90.0, -70.0, 90.0}
    assert set(ax.get_lines()[2].get_xdata()) == {-45.0, 0.0}


def test_fig_open_loop_draws_degrees_compressions_and_bounds(vsa_model):
    p = vsa_model.params
    t = np.linspace(0.0, 1.0, 11)
    X = np.zeros((11, 7))
    X[:, 0] = np.linspace(-np.pi / 2, -np.pi / 3, 11)
    X[:, 3], X[:, 4] = p.theta1_0 + 0.1, p.theta2_0
    fig = ch01_model.fig_open_loop(t, {"a": X, "b": X + 0.01}, vsa_model, states=("psi1", "theta1", "delta1"),
                                   styles={"b": dict(ls="--", color="k")}, title="open loop")
    ax = fig.axes
    assert len(ax) == 4 and not ax[3].get_visible()          # 3 panels on a 2x2 grid
    np.testing.assert_allclose(ax[0].get_lines()[0].get_ydata(), np.rad2deg(X[:, 0]))
    np.testing.assert_allclose(ax[1].get_lines()[1].get_ydata(), X[:, 3] + 0.01)
    assert ax[0].get_lines()[1].get_linestyle() == "--" and ax[0].get_lines()[1].get_color() == "k"
    d1 = p.delta0 - p.rho * (X[:, 0] + np.pi / 2) + p.rho_p * (X[:, 3] - p.theta1_0)     # by hand, in mm
    np.testing.assert_allclose(ax[2].get_lines()[0].get_ydata(), 1e3 * d1, rtol=1e-10)
    assert _hlines(ax[2], 2) == pytest.approx([1.0, 35.0])
    assert [a.get_ylabel() for a in ax[:3]] == [r"$\psi_1$ (deg)", r"$\theta_1$ (rad)", r"$\delta_1$ (mm)"]
    assert fig.get_suptitle() == "open loop"
    assert len(ch01_model.fig_open_loop(t, {"a": X}, vsa_model).axes) == 1


def test_fig_linearization_error_draws_slope_two_guide_and_marks():
    d = np.logspace(-3, 0, 7)
    ax = ch02_linearization.fig_linearization_error(d, {"a": 3 * d**2, "b": d}, vlines={"kink": 0.2}).axes[0]
    assert ax.get_xscale() == ax.get_yscale() == "log"
    lines = ax.get_lines()
    np.testing.assert_allclose(lines[1].get_ydata(), d)
    np.testing.assert_allclose(lines[2].get_ydata(), 3 * d**2)     # the guide through "a"
    assert lines[3].get_xdata()[0] == 0.2 and lines[3].get_label() == "kink"


def test_fig_discretization_error_draws_both_panels():
    Ts = np.array([1e-3, 1e-2, 2e-2])
    rad = {"exact": np.array([0.999, 0.99, 0.98]), "Euler": np.array([0.9999, 0.999, 1.3])}
    fig = ch03_discretization.fig_discretization_error(Ts, {"e": Ts**2}, rad, marks={"Ts": 0.01},
                                                       styles={"Euler": dict(ls="--")})
    ax_e, ax_r = fig.axes
    np.testing.assert_allclose(ax_e.get_lines()[0].get_xdata(), [1.0, 10.0, 20.0])  # ms
    np.testing.assert_allclose(ax_e.get_lines()[0].get_ydata(), Ts**2)
    np.testing.assert_allclose(ax_r.get_lines()[1].get_ydata(), rad["Euler"])
    assert ax_r.get_lines()[1].get_linestyle() == "--"
    assert ax_r.get_ylim() == pytest.approx((0.96, 1.1))
    assert any(ln.get_xdata()[0] == 10.0 for ln in ax_r.get_lines()[2:])


def test_fig_prediction_matrices_shows_log_magnitudes_and_zeros():
    # double integrator, Ts = 0.1: H block (i, j) = C A^{i-1-j} B, a closed form
    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([[0.005], [0.1]])
    fig = ch04_prediction_qp.fig_prediction_matrices(prediction_matrices(A, B, np.eye(2)[:1], np.zeros((1, 1)), 4))
    img_h, img_hx = fig.axes[0].images[0].get_array(), fig.axes[1].images[0].get_array()
    assert img_h.shape == (4, 4) and img_hx.shape == (10, 4)
    for i in range(4):
        for j in range(4):
            if j < i:
                assert img_h[i, j] == pytest.approx(np.log10(0.005 + 0.01 * (i - 1 - j)), abs=1e-12)
            else:
                assert np.ma.is_masked(img_h[i, j])             # exact zero: white
    assert np.all(np.ma.getmaskarray(img_hx)[:2])              # x^k does not depend on the inputs
    assert img_hx[3, 0] == pytest.approx(np.log10(0.1))        # velocity of x^{k+1} from u^k


def test_fig_steady_state_offset_draws_the_errors_in_degrees(vsa_model):
    t = np.arange(0.0, 1.0, 0.01)
    ref = np.where(t >= 0.5, np.deg2rad(-70.0), np.deg2rad(-90.0))
    u = np.tile([0.5, -0.1, 0.0], (t.size, 1))

    def run(psi):
        X = np.zeros((t.size, 7))
        X[:, 0] = psi
        return _run(vsa_model, X, u, r=np.column_stack([ref, np.zeros(t.size)]))
    runs = {"exact": run(ref), "offset": run(ref + np.deg2rad(0.25))}
    fig = ch05_increments_constraints.fig_steady_state_offset(runs, t_from=0.5)
    ax_psi, ax_err, ax_u = fig.axes
    assert ax_err.get_yscale() == "log"
    (t_err, e_exact), (_, e_off) = (ln.get_data() for ln in ax_err.get_lines())
    assert t_err.min() >= 0.5
    np.testing.assert_allclose(e_exact, 1e-12)                 # zero error, floored
    np.testing.assert_allclose(e_off, 0.25, rtol=1e-10)        # 0.25 deg
    np.testing.assert_allclose(ax_psi.get_lines()[2].get_ydata()[-1], -70.0 + 0.25)
    assert len(ax_u.get_lines()) == 4
    np.testing.assert_allclose(ax_u.get_lines()[1].get_ydata(), -0.1)
    assert ax_u.get_ylabel() == "$I_1$ (solid), $I_2$ (dashed) (A)"
    assert ax_err.get_ylabel() == r"$|\psi_1 - \psi_{1,ref}|$ (deg)"


# --- chapters 6-8 ----------------------------------------------------------------------------
def test_fig_reference_draws_degrees_and_the_holding_band(vsa_model):
    ref = paper_reference().truncated(1.5)
    ax_p, ax_v = ch06_closed_loop.fig_reference(ref, vsa_model).axes
    np.testing.assert_allclose(ax_p.get_lines()[0].get_ydata(), np.rad2deg(ref.r[:, 0]))
    np.testing.assert_allclose(ax_v.get_lines()[0].get_ydata(), ref.r[:, 1])
    band = [line.get_ydata()[0] for line in ax_p.get_lines()[1:3]]
    # the band edges: equilibrium() holds there and fails 0.25 deg outside
    for edge, out in ((band[0], band[0] - 0.25), (band[1], band[1] + 0.25)):
        vsa_model.equilibrium(np.deg2rad(edge))
        with pytest.raises(ValueError):
            vsa_model.equilibrium(np.deg2rad(out))
    assert ax_p.get_ylabel() == r"$\psi_{1,ref}$ (deg)"
    assert len(ch06_closed_loop.fig_reference(ref).axes[0].get_lines()) == 2    # no band without a model


def test_fig_stage_times_prints_the_medians_in_ms():
    t = np.arange(5) * 0.01
    times = {"linearize": np.array([1, 2, 3, 4, 5]) * 1e-4, "solve": np.array([5, 1, 1, 1, 9]) * 1e-3}
    fig = ch06_closed_loop.fig_stage_times(t, times, iterations=np.array([1, 1, 7, 2, 1]), Ts=0.01)
    assert len(fig.axes) == 3
    assert [txt.get_text() for txt in fig.axes[0].texts] == ["0.300", "1.000"]    # medians in ms
    np.testing.assert_allclose(fig.axes[1].get_lines()[1].get_ydata(), [5, 1, 1, 1, 9])
    assert fig.axes[1].get_lines()[2].get_ydata()[0] == 10.0                     # Ts in ms
    assert fig.axes[2].get_title() == "median 1, max 7"


def test_fig_constraint_activity_raster_and_percentages():
    act = {"a": np.array([0, 1, 1, 0]), "b": np.array([-1, 0, 0, 0])}
    ax = ch06_closed_loop.fig_constraint_activity(np.arange(4) * 0.01, act).axes[0]
    np.testing.assert_array_equal(ax.images[0].get_array(), [[0, 1, 1, 0], [-1, 0, 0, 0]])
    assert [lab.get_text() for lab in ax.get_yticklabels()] == ["a  (0.0% lo, 50.0% hi)", "b  (25.0% lo, 0.0% hi)"]


def test_fig_prediction_error_draws_prediction_minus_truth(vsa_model):
    t = np.arange(3) * 0.01
    plant = np.zeros((3, 7))
    model_a = plant.copy()
    model_a[:, 0] = np.deg2rad([0.0, 1.0, -2.0])
    model_a[:, 1] = [0.0, 0.5, 0.25]
    ax_psi, ax_v = ch07_nmpc.fig_prediction_error(t, {"plant": plant, "a": model_a}, vsa_model,
                                                  states=("psi1", "dpsi1")).axes
    np.testing.assert_allclose(ax_psi.get_lines()[0].get_ydata(), [0.0, 1.0, -2.0])
    np.testing.assert_allclose(ax_v.get_lines()[0].get_ydata(), [0.0, 0.5, 0.25])
    np.testing.assert_allclose(ax_psi.get_lines()[0].get_xdata(), [0.0, 10.0, 20.0])
    assert ax_psi.get_legend().get_texts()[0].get_text() == "a (max 2)"
    assert ax_v.get_ylabel() == r"$\dot\psi_1$ error (rad/s)"


def test_fig_solver_iterations_draws_each_series_and_the_reference():
    t = np.arange(5) * 0.01
    it = {"warm": np.array([3, 4, 30, 5, 4]), "cold": np.array([12, 13, 40, 14, 12])}
    fig = ch07_nmpc.fig_solver_iterations(t, it, reference=np.deg2rad([-90.0, -90.0, -70.0, -70.0, -70.0]),
                                          limit=25)
    ax_r, ax = fig.axes
    np.testing.assert_allclose(ax_r.get_lines()[0].get_ydata(), [-90, -90, -70, -70, -70])
    lines = ax.get_lines()
    np.testing.assert_array_equal(lines[0].get_ydata(), it["warm"])
    np.testing.assert_array_equal(lines[1].get_ydata(), it["cold"])
    assert lines[2].get_ydata()[0] == 25                        # the limit
    assert [txt.get_text() for txt in ax.get_legend().get_texts()] == ["warm (median 4, max 30)",
                                                                      "cold (median 13, max 40)"]
    assert len(ch07_nmpc.fig_solver_iterations(t, {"a": np.ones(5)}).axes) == 1


def test_fig_stage_split_stacks_the_mean_stage_times_in_ms():
    splits = {"A": {"lin": np.array([1e-4, 3e-4]), "solve": np.array([2e-4, 2e-4]),
                    "total": np.array([0.4e-3, 0.6e-3]), "prepare": np.array([np.nan, np.nan])},
              "B": {"shift": np.array([1e-4, 1e-4]), "solve": np.array([1e-3, np.nan])}}
    ax = ch08_reproduction.fig_stage_split(splits).axes[0]
    bars = ax.patches
    # A: lin 0.2 ms, solve 0.2 ms, other = 0.5 - 0.4 = 0.1 ms (prepare not run); B: shift 0.1, solve 1.0
    np.testing.assert_allclose([b.get_width() for b in bars], [0.2, 0.2, 0.1, 0.1, 1.0])
    np.testing.assert_allclose([b.get_x() for b in bars], [0.0, 0.2, 0.4, 0.0, 0.1])
    assert bars[1].get_facecolor() == bars[4].get_facecolor() != bars[0].get_facecolor()
    texts = [t.get_text() for t in ax.texts]
    assert "0.500 ms" in texts and "1.100 ms" in texts
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["lin", "solve", "other", "shift"]


def test_fig_input_variation_draws_the_cumulative_sum(vsa_model):
    u = np.array([[0.0, 0.0, 0.0], [1.0, -0.5, 0.1], [0.5, -0.5, 0.3], [0.5, 0.5, 0.0]])
    r = np.column_stack([np.deg2rad([-90.0, -70.0, -70.0, -70.0]), np.zeros(4)])
    ax1, ax2, ax3 = ch08_reproduction.fig_input_variation({"SLMPC": _run(vsa_model, np.zeros((4, 7)), u, r=r)},
                                                          vsa_model).axes
    np.testing.assert_allclose(ax1.get_lines()[0].get_ydata(), [0.0, 1.0, 1.5, 1.5])
    np.testing.assert_allclose(ax2.get_lines()[0].get_ydata(), [0.0, 0.5, 0.5, 1.5])
    np.testing.assert_allclose(ax3.get_lines()[0].get_ydata(), [0.0, 0.1, 0.3, 0.6])
    assert ax1.get_lines()[1].get_xdata()[0] == pytest.approx(0.01)        # the step at t = 0.01
    assert ax3.get_legend().get_texts()[0].get_text() == "SLMPC (0.6 A)"
    assert ax1.get_title() == "I1" and ax1.get_ylabel() == r"cumulative $\sum |\Delta u|$ (A)"


# --- the paper's figures -----------------------------------------------------------------------
def test_fig3_fig4_compressions_draw_the_quantities_by_name(vsa_model):
    rng = np.random.default_rng(3)
    X, U = rng.normal(size=(6, 7)), rng.normal(size=(6, 3))
    res = _run(vsa_model, X, U)
    ax = paper.fig3({"SLMPC": res, "mine": res}, vsa_model).axes
    assert len(ax) == 6
    ref, slmpc = _ydata(ax[0])[:2]
    np.testing.assert_allclose(ref, np.rad2deg(X[:, 0] + 0.01))               # the reference, first
    np.testing.assert_allclose(slmpc, np.rad2deg(X[:, 0]))
    np.testing.assert_allclose(_ydata(ax[1])[0], X[:, 1] + 0.01)
    np.testing.assert_allclose(_ydata(ax[1])[1], X[:, 1])
    np.testing.assert_allclose(_ydata(ax[2])[0], X[:, 2])
    np.testing.assert_allclose(_ydata(ax[5])[1], U[:, 2])
    assert ax[5].get_lines()[1].get_color() == "C5"                            # an unnamed controller: C{i+4}
    assert [a.get_ylabel() for a in ax] == [r"$\psi_1$ (deg)", r"$\dot\psi_1$ (rad/s)", r"$\dot\zeta_1$ (rad/s)",
                                            "$I_1$ (A)", "$I_2$ (A)", "$I_w$ (A)"]
    assert _hlines(ax[2], 2) == list(vsa_model.constraints.state["dzeta1"])    # the wheel speed's bounds
    assert _hlines(ax[3], 2) == [vsa_model.constraints.u_lower[0], vsa_model.constraints.u_upper[0]]
    assert len(ax[0].get_lines()) == 3                                         # the link is not bounded
    fig = paper.fig4({"SLMPC": res}, vsa_model)
    for a, col in zip(fig.axes, (3, 4, 5, 6)):
        np.testing.assert_allclose(a.get_lines()[0].get_ydata(), X[:, col])
    assert fig.axes[3].get_ylabel() == r"$\dot\theta_2$ (rad/s)"
    assert _hlines(fig.axes[2], 1) == [-5.0, 5.0]
    ax = paper.fig_compressions({"SLMPC": res}, vsa_model).axes
    np.testing.assert_allclose(ax[1].get_lines()[0].get_ydata(), 1e3 * vsa_model.compressions(X)[:, 1])
    assert [a.get_ylabel() for a in ax] == [r"$\delta_1$ (mm)", r"$\delta_2$ (mm)"]


def test_the_figures_carry_no_figure_numbers_of_their_own(vsa_model):
    res = _run(vsa_model, np.zeros((3, 7)), np.zeros((3, 3)))
    for fig in (paper.fig3({"SLMPC": res}, vsa_model), paper.fig4({"SLMPC": res}, vsa_model),
                ch00_introduction.fig_scheme(), ch01_model.fig_nee(vsa_model)):
        titles = [fig.get_suptitle()] + [a.get_title() for a in fig.axes] + [t.get_text() for t in fig.texts]
        assert not any(re.search(r"\bFig(ure|\.)\s*\d", s) for s in titles), titles
    assert "Fig. 3" in paper.fig3.__doc__ and "Fig. 4" in paper.fig4.__doc__


def test_figures_follow_the_metadata_of_the_robot_without_wheel():
    m = NoWheelVSAModel()
    rng = np.random.default_rng(4)
    X, U = rng.normal(size=(5, 6)) * 0.01, rng.normal(size=(5, 2))
    res = _run(m, X, U)
    assert [a.get_ylabel() for a in paper.fig3({"SLMPC": res}, m).axes] == [
        r"$\psi_1$ (deg)", r"$\dot\psi_1$ (rad/s)", "$I_1$ (A)", "$I_2$ (A)"]
    for a, col in zip(paper.fig4({"SLMPC": res}, m).axes, (2, 3, 4, 5)):     # x = [psi, dpsi, th1, th2, dth1, dth2]
        np.testing.assert_allclose(a.get_lines()[0].get_ydata(), X[:, col])
    ax = paper.fig_compressions({"SLMPC": res}, m).axes
    p = m.params
    d2 = p.delta0 + p.rho * (X[:, 0] + np.pi / 2) - p.rho_p * (X[:, 3] - p.theta2_0)     # by hand
    np.testing.assert_allclose(ax[1].get_lines()[0].get_ydata(), 1e3 * d2, rtol=1e-10)
    assert _hlines(ax[1], 1) == pytest.approx([1.0, 35.0])
    fig = ch01_model.fig_open_loop(res.t, {"a": X}, m, states=("dtheta2", "delta1"))
    np.testing.assert_allclose(fig.axes[0].get_lines()[0].get_ydata(), X[:, 5])
    assert fig.axes[1].get_ylabel() == r"$\delta_1$ (mm)"
    legend = ch14_tuning.fig_tuning(res, m).axes[1].get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["I1", "I2"]


def test_fig_timing_draws_ms_the_medians_and_shared_bins(vsa_model):
    runs = {"SLMPC": _run(vsa_model, np.zeros((4, 7)), np.zeros((4, 3))),
            "NMPC (RTI)": _run(vsa_model, np.zeros((3, 7)), np.zeros((3, 3)))}
    runs["SLMPC"].compute_time[:] = [1e-3, 2e-3, 2e-3, 4e-3]
    runs["NMPC (RTI)"].compute_time[:] = [5e-3, 6e-3, 7e-3]
    ax_t, ax_h = paper.fig_timing(runs, Ts=0.01).axes
    np.testing.assert_allclose(ax_t.get_lines()[0].get_ydata(), [1.0, 2.0, 2.0, 4.0])
    assert [t.get_text() for t in ax_t.get_legend().get_texts()] == ["SLMPC (median 2.00 ms)",
                                                                     "NMPC (RTI) (median 6.00 ms)"]
    assert ax_t.get_lines()[1].get_color() == "C2"
    assert ax_t.get_lines()[2].get_ydata()[0] == 10.0                              # Ts in ms
    edges = ax_h.patches[0].get_xy()[:, 0]
    assert edges.min() == pytest.approx(1.0) and edges.max() == pytest.approx(7.0)   # bins shared by both


def test_fig_error_draws_output_minus_reference_in_degrees():
    y = np.column_stack([np.deg2rad([1.0, -1.0, 2.0, 0.0]), np.zeros(4)])
    res = SimResult(t=np.arange(4) * 0.01, x=np.zeros((4, 7)), u=np.zeros((4, 3)), y=y, r=np.zeros((4, 2)),
                    compute_time=np.zeros(4), status=np.array(["optimal"] * 4))
    ax = paper.fig_error({"SLMPC": res}).axes[0]
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), [1.0, -1.0, 2.0, 0.0])
    assert ax.get_legend().get_texts()[0].get_text() == f"SLMPC (RMSE {np.sqrt(6 / 4):.2f}°)"
    assert ax.get_ylabel() == r"$\psi_1 - \psi_{1,ref}$ (deg)"


def test_label_helpers():
    assert mathtext_symbol("delta2") == r"$\delta_2$"
    assert mathtext_symbol("dtheta1") == r"$\dot\theta_1$"
    assert mathtext_symbol("Iw") == "$Iw$"
    assert reference_symbol(r"$\psi_1$") == r"$\psi_{1,ref}$"
    assert reference_symbol(r"$x_{10}$") == r"$x_{10,ref}$"


# --- chapter 10 ------------------------------------------------------------------------------
def test_fig_rmse_time_draws_ms_the_real_time_diagonal_and_markers():
    a = pd.DataFrame({"Ts": [0.01, 0.002, 0.005], "rmse_deg": [0.8, 0.7, 0.75], "time_ms_median": [0.3, 8.0, 1.0],
                      "time_ms_p95": [0.5, 12.0, 2.0], "time_ms_max": [1.0, 30.0, 4.0]})
    b = {"Ts": [0.01, 0.02], "rmse_deg": [0.9, 1.0], "time_ms_median": [0.3, 0.2], "time_ms_p95": [0.4, 0.3],
         "time_ms_max": [0.6, 0.5]}
    nmpc = {"Ts": 0.01, "rmse_deg": 0.83, "time_ms_median": 1.05, "time_ms_p95": 1.6, "time_ms_max": 2.1}
    ax_e, ax_t = ch10_sampling_time.fig_rmse_time({"A": a, "B": b}, markers={"NMPC": nmpc}, timed=("A", "NMPC")).axes
    lines = ax_e.get_lines()
    np.testing.assert_allclose(lines[0].get_xdata(), [2.0, 5.0, 10.0])           # sorted, in ms
    np.testing.assert_allclose(lines[0].get_ydata(), [0.7, 0.75, 0.8])
    np.testing.assert_allclose(lines[2].get_data(), [[10.0], [0.83]])
    assert ax_t.get_yscale() == "log" and ax_e.get_xscale() == "log"
    t_lines = {ln.get_label(): ln for ln in ax_t.get_lines()}
    assert "B: median" not in t_lines                                              # only the timed series
    np.testing.assert_allclose(t_lines["A: median"].get_ydata(), [8.0, 1.0, 0.3])
    xd, yd = t_lines["real-time limit: time = Ts"].get_data()
    np.testing.assert_allclose(xd, yd)                                             # the diagonal time = Ts
    segs = [s for c in ax_t.collections for s in c.get_segments()]                # median to p95 bars
    np.testing.assert_allclose(sorted(s[1, 1] for s in segs), [0.5, 1.6, 2.0, 12.0])
    assert [t.get_text() for t in ax_e.get_xticklabels()] == ["2", "5", "10", "20"]


def test_fig_rmse_time_other_axis_draws_the_horizontal_limit():
    tab = {"horizon": [5, 10, 20], "rmse_deg": [3.0, 2.0, 1.0], "time_ms_median": [0.2, 0.25, 0.4],
           "time_ms_p95": [0.3, 0.4, 0.6], "time_ms_max": [1.0, 1.0, 2.0]}
    ax_e, ax_t = ch10_sampling_time.fig_rmse_time({"SLMPC": tab}, x="horizon", Ts=0.01, xlabel="n_p").axes
    np.testing.assert_allclose(ax_e.get_lines()[0].get_xdata(), [5, 10, 20])
    limit = [ln for ln in ax_t.get_lines() if ln.get_label().startswith("real-time")][0]
    np.testing.assert_allclose(limit.get_ydata(), [10.0, 10.0])
    assert ax_e.get_xlabel() == "n_p"


def test_fig_formulations_draws_the_share_of_the_period():
    tab = {"formulation": ["dense", "dense", "blocked"], "Ts": [0.01, 0.002, 0.002], "rmse_deg": [0.6, 0.5, 0.55],
           "time_ms_p99": [0.5, 9.0, 0.9], "time_ms_max": [1.0, 12.0, 1.5]}
    ax_e, ax_t = ch10_sampling_time.fig_formulations(tab, formulations=("blocked", "dense")).axes
    lines = {ln.get_label(): ln for ln in ax_e.get_lines()}
    np.testing.assert_allclose(lines["dense"].get_data(), [[2.0, 10.0], [0.5, 0.6]])    # sorted by Ts
    assert lines["blocked"].get_color() == "C0"
    share = [ln for ln in ax_t.get_lines() if ln.get_label() == "dense: p99"][0]
    np.testing.assert_allclose(share.get_ydata(), [4.5, 0.05])                     # p99 / Ts
    assert [t.get_text() for t in ax_t.get_xticklabels()] == ["2", "10"]


# --- chapters 11 and 11b ---------------------------------------------------------------------
def test_fig_velocity_estimates_draws_steps_and_rms_errors():
    t = np.arange(0.0, 0.1, 0.01)
    true = np.sin(20 * t)
    lagged = np.concatenate([[true[0]], true[:-1]])                                # one sample late
    a0, a1 = ch11_emulation.fig_velocity_estimates(t, true, {"late": lagged}, bound=0.5, t_window=(0.02, 0.08)).axes
    w = (t >= 0.02 - 1e-9) & (t <= 0.08 + 1e-9)
    np.testing.assert_allclose(a0.get_lines()[0].get_ydata(), true[w])
    err = [ln for ln in a1.get_lines() if ln.get_label().startswith("late")][0]
    np.testing.assert_allclose(err.get_ydata(), lagged[w] - true[w])
    assert err.get_label() == f"late (RMS {np.sqrt(np.mean((lagged[w] - true[w]) ** 2)):.2f})"
    assert _hlines(a0, 2) == [-0.5, 0.5]


def test_fig_state_variants_labels_the_violation(vsa_model):
    t = np.arange(0.0, 1.0, 0.01)
    ideal = _run(vsa_model, np.zeros((t.size, 7)), np.zeros((t.size, 3)))
    fast = _run(vsa_model, np.zeros((t.size, 7)), np.zeros((t.size, 3)))
    fast.x[:, 5] = 7.5 * np.sin(2 * np.pi * t)                                     # dtheta1 peaks at 7.5 > 5
    (ax,) = ch11_emulation.fig_state_variants({"SLMPC": {"ideal": ideal, "fast": fast}}, vsa_model, "dtheta1",
                                              t_window=(0.0, 0.5)).axes
    labels = [ln.get_label() for ln in ax.get_lines()]
    peak = 7.5 * np.sin(2 * np.pi * t[t <= 0.5 + 1e-9]).max()
    assert labels[:2] == ["ideal (exceeds by 0)", f"fast (exceeds by {peak - 5.0:.2g})"]
    assert _hlines(ax, 2) == [-5.0, 5.0]
    assert ax.get_ylabel() == r"$\dot\theta_1$ (rad/s)"


def test_fig_emulation_summary_bar_lengths_are_the_table():
    table = pd.DataFrame({"variant": ["ideal", "ideal", "noisy", "noisy"], "controller": ["SLMPC", "NMPC (RTI)"] * 2,
                          "rmse": [0.8, 0.83, 0.9, 1.1], "tv": [50.0, 30.0, 500.0, 100.0]})
    ax_rmse, ax_tv = ch11_emulation.fig_emulation_summary(table, {"rmse": "RMSE (deg)", "tv": "TV (A)"}).axes
    assert sorted(p.get_width() for p in ax_tv.patches) == [30.0, 50.0, 100.0, 500.0]
    bars = sorted(ax_rmse.patches, key=lambda p: p.get_y())
    np.testing.assert_allclose([b.get_width() for b in bars], [1.1, 0.9, 0.83, 0.8])   # bottom to top
    ticks = {t.get_text(): y for t, y in zip(ax_rmse.get_yticklabels(), ax_rmse.get_yticks())}
    assert ticks["ideal"] > ticks["noisy"]                                         # table order, top to bottom


def test_fig_sensitivity_draws_each_line():
    x = np.array([0.0, 1.0, 2.0])
    (ax,) = ch11_emulation.fig_sensitivity([("delay (ms)", x, {"SLMPC": 2 * x, "NMPC (RTI)": x ** 2})],
                                           "violation").axes
    ys = {ln.get_label(): ln.get_ydata() for ln in ax.get_lines()}
    np.testing.assert_array_equal(ys["SLMPC"], [0.0, 2.0, 4.0])
    np.testing.assert_array_equal(ys["NMPC (RTI)"], [0.0, 1.0, 4.0])


def test_fig_augmented_model_draws_the_magnitudes_and_outlines_the_model_block():
    A = np.array([[0.0, 1.0, 0.0, 0.0], [-40.0, -0.5, 0.0, 3.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    fig = ch11b_estimation.fig_augmented_model(A, H, ["q", "dq", "a", "d"], ["q", "a"], 2)
    a0, a1 = fig.axes[:2]                                                          # axes[2]: the colour bar
    img = a0.images[0].get_array()
    np.testing.assert_array_equal(np.ma.getmaskarray(img), A == 0.0)
    np.testing.assert_allclose(img.compressed(), np.abs(A[A != 0.0]))
    texts = sorted(t.get_text() for t in a0.texts if t.get_text() != "the controller's model block")
    assert texts == sorted(f"{v:.3g}" for v in A[A != 0.0])
    (box,) = a0.patches
    assert (box.get_xy(), box.get_width(), box.get_height()) == ((-0.5, -0.5), 2, 2)
    assert [t.get_text() for t in a1.get_yticklabels()] == ["y: q", "y: a"]


def test_fig_consistency_labels_the_share_inside_each_band():
    rng = np.random.default_rng(3)
    nees = {"gauss": rng.uniform(5.0, 11.0, 50), "floor": rng.uniform(6.0, 9.0, 50)}
    nis = {"gauss": rng.uniform(2.0, 6.0, 50)}
    band, band_nis = (6.3, 9.8), (2.9, 5.3)
    fig = ch11b_estimation.fig_consistency(np.arange(50), nees, band, nis, band_nis)
    assert len(fig.axes) == 2
    for ax, series, (lo, hi) in ((fig.axes[0], nees, band), (fig.axes[1], nis, band_nis)):
        assert [ln.get_label() for ln in ax.get_lines()] == [
            f"{k} ({100 * np.mean((v >= lo) & (v <= hi)):.0f}% inside)" for k, v in series.items()]
        for ln, v in zip(ax.get_lines(), series.values()):
            np.testing.assert_array_equal(ln.get_ydata(), v)
        span = ax.patches[0]
        assert span.get_y() == pytest.approx(lo) and span.get_y() + span.get_height() == pytest.approx(hi)
    assert len(ch11b_estimation.fig_consistency(np.arange(3), {"a": np.ones(3)}, (0.5, 2.0)).axes) == 1


def test_fig_offset_free_steady_error_zoom_and_torque_estimates(vsa_model):
    t = np.arange(0.0, 2.0, 0.01)
    e_plain = np.where(t < 0.3, -10.0, 0.4)                                        # deg: a step, then an offset
    e_free = np.where(t < 0.3, -10.0, 0.01 * np.sin(40 * t))

    def run(e_deg, kind, d):
        X = np.zeros((t.size, 7))
        X[:, 0] = np.deg2rad(e_deg)
        return _run(vsa_model, X, np.zeros((t.size, 3)), r=np.zeros((t.size, 2)), disturbance_est=d,
                    meta={"estimator": {"disturbance": kind}})
    runs = {"EKF": run(e_plain, None, np.zeros((t.size, 0))),
            "EKF + link torque": run(e_free, "input", np.full((t.size, 1), 0.1)),
            "EKF + offset": run(e_plain, "output", np.full((t.size, 1), 0.02))}   # rad: not a torque
    top, bottom = ch11b_estimation.fig_offset_free({"torque": runs}, settle=0.5,
                                                   true_disturbance={"torque": 0.1}).axes
    last = t >= t[-1] - 0.5 - 1e-9
    assert [ln.get_label() for ln in top.get_lines()[1:]] == [
        f"EKF (steady {np.mean(np.abs(e_plain[last])):.3f}°)",
        f"EKF + link torque (steady {np.mean(np.abs(e_free[last])):.3f}°)",
        f"EKF + offset (steady {np.mean(np.abs(e_plain[last])):.3f}°)"]
    np.testing.assert_allclose(top.get_lines()[1].get_ydata(), e_plain)
    lo, hi = top.get_ylim()
    assert lo > -10.0 and hi >= 0.4                                                # zoomed past the initial step
    assert [ln.get_label() for ln in bottom.get_lines()] == ["EKF + link torque", "true"]
    assert bottom.get_lines()[1].get_ydata()[0] == pytest.approx(0.1)
    assert top.get_ylabel() == r"$\psi_1 - \psi_{1,ref}$ (deg)"


# --- chapter 12 ------------------------------------------------------------------------------
def test_fig_monte_carlo_ecdf_nominal_and_failed_count():
    rng = np.random.default_rng(0)
    a, b = rng.normal(1.0, 0.1, 50), rng.normal(1.2, 0.1, 50)
    table = pd.DataFrame({"controller": ["SLMPC"] * 51 + ["NMPC (RTI)"] * 50, "rmse": np.concatenate([a, [np.nan], b]),
                          "failed": [False] * 50 + [True] + [False] * 50})
    fig = ch12_robustness.fig_monte_carlo(table, {"rmse": "RMSE"}, nominal={"SLMPC": {"rmse": 1.0}})
    assert fig.get_suptitle() == "100 runs (1 failed); dashed: nominal plant"
    ax_h, ax_e = fig.axes
    ecdf = [ln for ln in ax_e.get_lines() if ln.get_label().startswith("SLMPC")][0]
    np.testing.assert_allclose(ecdf.get_xdata()[1:], np.sort(a))
    np.testing.assert_allclose(ecdf.get_ydata(), np.arange(51) / 50)
    assert f"median {np.median(a):.3g}" in ecdf.get_label()
    for ax in (ax_h, ax_e):
        assert any(ln.get_linestyle() == "--" and ln.get_xdata()[0] == 1.0 for ln in ax.get_lines())


def test_fig_paired_runs_and_log_axes():
    x, y = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.0, 1.0, 4.0, 5.0])          # x smaller in 3 of 4
    (ax,) = ch12_robustness.fig_paired_runs({"RMSE": x}, {"RMSE": y}).axes
    assert ax.get_title() == "SLMPC smaller in 75% of the plants"
    np.testing.assert_array_equal(ax.collections[0].get_offsets(), np.column_stack([x, y]))
    rmse = np.array([0.8, 0.9, 1.1, 2500.0])                                       # a lost run
    table = pd.DataFrame({"controller": ["SLMPC"] * 4, "rmse": rmse, "relaxed": [0.0, 0.1, 0.2, 0.9],
                          "failed": [False] * 4})
    ax_h_rmse, _, ax_e_rmse, ax_e_rel = ch12_robustness.fig_monte_carlo(
        table, {"rmse": "RMSE", "relaxed": "relaxed"}, logx=["rmse"], bins=5).axes
    assert ax_e_rmse.get_xscale() == "log" and ax_e_rel.get_xscale() == "linear"
    poly = ax_h_rmse.patches[0].get_xy()[:, 0]                                     # log bins over the values
    assert poly.min() == pytest.approx(0.8) and poly.max() == pytest.approx(2500.0)
    fmt = ax_e_rmse.xaxis.get_major_formatter()
    assert fmt(20.0, 0) == "20" and fmt(0.5, 0) == "0.5"
    (ax,) = ch12_robustness.fig_paired_runs({"RMSE": rmse}, {"RMSE": rmse * 1.1}, log=True).axes
    assert ax.get_xscale() == ax.get_yscale() == "log"


# --- chapter 13 ------------------------------------------------------------------------------
@pytest.mark.slow          # the arm's model is derived and generated first (~4 s)
def test_the_arm_figures_draw_its_run_and_poses():
    arm = VSAArmModel()
    x0, u0 = arm.initial_state()
    rng = np.random.default_rng(5)
    X = x0 + 0.01 * rng.normal(size=(4, arm.n_x))
    U = u0 + 0.1 * rng.normal(size=(4, arm.n_u))
    res = _run(arm, X, U)
    ax = ch13_second_robot.fig_arm_closed_loop(res, arm).axes
    k = arm.output_names.index("psi2")
    np.testing.assert_allclose(_ydata(ax[1])[0], np.rad2deg(res.r[:, k]))
    np.testing.assert_allclose(_ydata(ax[1])[1], np.rad2deg(X[:, arm.state_index("psi2")]))
    for j in range(arm.n_u):
        np.testing.assert_allclose(_ydata(ax[2])[j], U[:, j])
    np.testing.assert_allclose(_ydata(ax[3])[1], 1e3 * arm.compressions(X)[:, 1])
    np.testing.assert_allclose(_ydata(ax[4])[1], X[:, arm.state_index("dtheta2")])
    assert _hlines(ax[2], arm.n_u) == [arm.u_lower[0], arm.u_upper[0]]
    assert [a.get_ylabel() for a in ax[2:]] == ["currents (A)", "compression (mm)", "motor speed (rad/s)",
                                                "motor angle (rad)"]
    ax = ch13_second_robot.fig_arm_poses(arm, {"hanging": x0}).axes[0]
    np.testing.assert_allclose(np.column_stack(ax.get_lines()[0].get_data()), arm.joint_positions(x0))
    ax = ch13_second_robot.fig_holding_region(arm, [-90.0, 0.0], [0.0], path_deg=np.array([[-90.0, 0.0]])).axes[0]
    held = ax.collections[0].get_array().reshape(1, 2)
    for i, psi1 in enumerate((-90.0, 0.0)):             # the grid's cells: where equilibrium() succeeds
        try:
            arm.equilibrium(np.deg2rad(psi1), 0.0)
            assert held[0, i] == 1.0
        except ValueError:
            assert held[0, i] == 0.0


def test_fig_modes_and_tuning_curves():
    ax = ch13_second_robot.fig_modes(np.array([-1 + 6j, -1 - 6j, -14.0]), Ts=0.01, bound=0.2).axes[0]
    np.testing.assert_allclose(ax.get_lines()[0].get_xdata(), [-1, -1, -14])
    circle = np.column_stack(ax.get_lines()[1].get_data())
    np.testing.assert_allclose(np.hypot(*circle.T), 20.0)                          # |lambda| = bound / Ts
    axes = ch13_second_robot.fig_tuning_curves([10, 20, 40], {"RMSE": [4, 2, 1], "time": [1, 2, 3]}, "n_p",
                                               chosen=20, logx=True).axes
    np.testing.assert_array_equal(axes[1].get_lines()[0].get_ydata(), [1, 2, 3])
    assert axes[0].get_lines()[1].get_xdata()[0] == 20 and axes[0].get_xscale() == "log"


# --- chapter 14: the tuning panel ------------------------------------------------------------
def test_short_run_equals_a_direct_run_and_fig_tuning_draws_it():
    m = VSAModel()
    res, s = ch14_tuning.short_run(q_pos=50.0, r_wheel=0.5, Ts=0.02, horizon_time=0.2, duration=0.4, model=m)
    direct = simulate(SLMPC(m, Ts=0.02, horizon=10, Q=(50.0, 0.1), R=(1e-3, 1e-3, 0.5)), m,
                      paper_reference(Ts=0.02, duration=0.4))
    np.testing.assert_array_equal(res.u, direct.u)
    assert s["rmse_deg"] == pytest.approx(rmse_deg(direct)) and s["n"] == 21
    a0, a1 = ch14_tuning.fig_tuning(res, m, title="R = 0.5").axes
    np.testing.assert_allclose(_ydata(a0)[1], np.rad2deg(res.y[:, 0]))
    np.testing.assert_allclose(_ydata(a1)[2], res.u[:, 2])
    assert _hlines(a1, 3) == sorted([*m.u_lower, *m.u_upper])
    assert a1.get_ylabel() == "current (A)" and a0.figure.get_suptitle() == "R = 0.5"


def test_tuning_panel_builds():
    pytest.importorskip("ipywidgets")
    ui = ch14_tuning.tuning_panel(duration=0.1)
    sliders = [w for box in ui.children[0].children for w in box.children]
    assert [w.description for w in sliders] == ["Q ψ", "Q ψ̇", "R I1,I2", "R Iw", "Ts (s)", "horizon (s)"]
    assert [w.value for w in sliders] == [100.0, 0.1, 1e-3, 1e-1, 0.01, 0.2]        # the paper's tuning


# --- saving --------------------------------------------------------------------------------------
def test_save_figure_gives_the_same_bytes_twice(tmp_path, vsa_model):
    res = _run(vsa_model, np.zeros((3, 7)), np.zeros((3, 3)))          # mathtext labels, a legend with °
    a = save_figure(paper.fig_error({"SLMPC": res}, vsa_model), tmp_path / "one" / "f")
    b = save_figure(paper.fig_error({"SLMPC": res}, vsa_model), tmp_path / "two" / "f.svg")
    assert [p.name for p in a] == [p.name for p in b] == ["f.png", "f.pdf"]
    for pa, pb in zip(a, b):
        assert pa.read_bytes() == pb.read_bytes()
    png, pdf = a[0].read_bytes(), a[1].read_bytes()
    assert pdf.startswith(b"%PDF") and b"CreationDate" not in pdf and b"Matplotlib" not in pdf
    assert png.startswith(b"\x89PNG") and b"Software" not in png
    assert sorted(p.name for p in (tmp_path / "one").iterdir()) == ["f.pdf", "f.png"]     # no temporary files


class _Boom(Exception):
    pass


@pytest.mark.parametrize("exc", [_Boom, KeyboardInterrupt])
def test_save_figure_failure_leaves_the_old_file_and_no_temporary_one(tmp_path, monkeypatch, exc):
    fig, _ = plt.subplots()
    (tmp_path / "f.png").write_bytes(b"old")
    (tmp_path / "f.pdf").write_bytes(b"old")
    real = fig.savefig

    def failing(fname, **kw):
        if kw.get("format") == "pdf":
            fname.write(b"partial")
            raise exc("interrupted")
        return real(fname, **kw)

    monkeypatch.setattr(fig, "savefig", failing)
    with pytest.raises(exc):
        save_figure(fig, tmp_path / "f")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.pdf", "f.png"]
    assert (tmp_path / "f.png").read_bytes().startswith(b"\x89PNG")                  # replaced whole
    assert (tmp_path / "f.pdf").read_bytes() == b"old"                               # left as it was


def test_save_figure_files_follow_the_umask(tmp_path):
    fig, _ = plt.subplots()
    old = os.umask(0o027)
    try:
        paths = save_figure(fig, tmp_path / "f")
    finally:
        os.umask(old)
    assert [p.stat().st_mode & 0o777 for p in paths] == [0o640, 0o640]
