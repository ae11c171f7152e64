"""Path loss against hand-computed values and Al-Hourani's optimal elevation angles."""

import math

import numpy as np
import pytest

from uavctl.netmodel import (
    A2G_ENVIRONMENTS,
    GROUND_PATH_LOSS_PRESETS,
    a2g_path_loss_db,
    coverage_radius_m,
    free_space_path_loss_db,
    ground_path_loss_db,
    los_probability,
    optimal_altitude_m,
    optimal_elevation_deg,
)

PRESETS = {
    "suburban": (4.88, 0.43, 0.1, 21.0),
    "urban": (9.61, 0.16, 1.0, 20.0),
    "dense-urban": (12.08, 0.11, 1.6, 23.0),
    "highrise-urban": (27.23, 0.08, 2.3, 34.0),
    "paper": (9.61, 0.43, 0.1, 20.0),
}


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_match_al_hourani_and_the_paper(name):
    e = A2G_ENVIRONMENTS[name]
    assert (e.a, e.b, e.eta_los_db, e.eta_nlos_db) == PRESETS[name]


def test_path_loss_hand_computed():
    # H = 200 m, r = 500 m, paper preset, 2 GHz — computed by hand step by step
    h, r = 200.0, 500.0
    theta = math.degrees(math.atan(h / r))  # 21.801°
    p_los = 1.0 / (1.0 + 9.61 * math.exp(-0.43 * (theta - 9.61)))
    d = math.hypot(h, r)
    fspl = 20 * math.log10(4 * math.pi * 2e9 * d / 299_792_458.0)
    expected = fspl + p_los * 0.1 + (1 - p_los) * 20.0
    assert float(los_probability(h, r, "paper")) == pytest.approx(p_los, rel=1e-12)
    assert float(a2g_path_loss_db(h, r, "paper", 2e9)) == pytest.approx(expected, abs=1e-9)
    # and the absolute numbers, so a wrong constant cannot cancel out
    assert theta == pytest.approx(21.8014, abs=1e-4)
    assert p_los == pytest.approx(0.95164, abs=1e-5)
    assert fspl == pytest.approx(93.0924, abs=1e-3)
    assert float(a2g_path_loss_db(h, r, "paper")) == pytest.approx(94.1547, abs=1e-3)


def test_path_loss_uses_ten_log_of_squared_distance_not_the_papers_typo():
    h, r = 200.0, 1000.0
    fspl_from_square = 10 * math.log10(h * h + r * r) + 20 * math.log10(
        4 * math.pi * 2e9 / 299_792_458.0
    )
    assert float(free_space_path_loss_db(math.hypot(h, r))) == pytest.approx(fspl_from_square)


def test_path_loss_broadcasts():
    out = a2g_path_loss_db(np.array([[100.0], [200.0]]), np.array([0.0, 100.0, 1000.0]), "urban")
    assert out.shape == (2, 3)
    assert np.all(np.diff(out, axis=1) > 0)  # monotonic in horizontal distance


@pytest.mark.parametrize(
    ("env", "deg"),
    [("suburban", 20.34), ("urban", 42.44), ("dense-urban", 54.62), ("highrise-urban", 75.52)],
)
def test_optimal_elevation_angles(env, deg):
    assert optimal_elevation_deg(env) == pytest.approx(deg, abs=0.01)


def test_optimal_altitude_is_on_the_optimal_ray_and_maximises_coverage():
    h_opt, r_opt = optimal_altitude_m(103.0, "urban")
    assert math.degrees(math.atan2(h_opt, r_opt)) == pytest.approx(42.44, abs=0.01)
    assert coverage_radius_m(h_opt, 103.0, "urban") == pytest.approx(r_opt, rel=1e-6)
    for factor in (0.8, 1.2):
        assert coverage_radius_m(h_opt * factor, 103.0, "urban") < r_opt
    assert float(a2g_path_loss_db(200.0, coverage_radius_m(200.0, 103.0, "paper"), "paper")) == (
        pytest.approx(103.0, abs=1e-6)
    )


def test_ground_path_loss_presets():
    paper = GROUND_PATH_LOSS_PRESETS["paper"]
    assert float(ground_path_loss_db(1000.0, paper)) == pytest.approx(30 + 40 * 3)
    macro = GROUND_PATH_LOSS_PRESETS["3gpp-macro"]
    # 128.1 + 37.6·log10(d/km) at d = 2 km
    assert float(ground_path_loss_db(2000.0, macro)) == pytest.approx(
        128.1 + 37.6 * math.log10(2.0), abs=0.01
    )
