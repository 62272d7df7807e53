"""The spring-design inequalities (2.1), (2.2), (2.5): the admissible κ range and where the dissertation's
spring (0.1409 N·mm/deg) lies. The numbers are computed, recorded, and asserted as they actually are."""

from __future__ import annotations

import numpy as np
import pytest

from ballu_rt.model.pelvis_forces import pelvis_force_for_robot
from ballu_rt.model.spring_design import admissible_kappa, admissible_preload_deg
from ballu_rt.robot import load_robot
from ballu_rt.robot.units import N_PER_GF


def test_ballu2_spring_is_admissible_with_the_free_angle_reading(record_property: pytest.RecordProperty
                                                                ) -> None:
    robot = load_robot("ballu2")
    result = admissible_kappa(robot)
    print(result.describe())
    record_property("ballu2_kappa_range_nm_per_rad",
                    (result.kappa_min_nm_per_rad, result.kappa_max_nm_per_rad))
    assert robot.knees.spring_preload_at_straight_knee_deg == 45.0
    assert result.feasible and result.admits_robot_spring
    assert result.margin_ds_gf > 0 and result.margin_ss_gf > 0
    ratio = result.kappa_max_nm_per_rad / robot.knees.spring_stiffness_nm_per_rad
    assert ratio == pytest.approx(1.185, abs=0.01)  # 19 % of headroom below κ_max


def test_135_degrees_of_deflection_fails_inequality_2_2() -> None:
    """The other reading of '135°' (notes: fails narrowly in their pose; here clearly, by ≈ 12 gf)."""
    for name in ("ballu2", "ballu3"):
        result = admissible_kappa(load_robot(name), np.radians(135.0))
        print(result.describe())
        assert not result.admits_robot_spring
        assert result.margin_ss_gf < -10.0 and result.margin_ds_gf > 0


def test_ballu3_defaults_are_admissible_and_its_preload_range(record_property: pytest.RecordProperty) -> None:
    robot = load_robot("ballu3")
    result = admissible_kappa(robot)
    print(result.describe())
    assert result.admits_robot_spring
    assert not admissible_kappa(robot, np.radians(45.0)).admits_robot_spring  # BALLU2's 45°: fails by 0.14 gf
    preloads = admissible_preload_deg(robot)
    record_property("ballu3_admissible_preload_deg", preloads)
    assert preloads is not None and preloads[0] == 0.0 and 40.0 < preloads[1] < 45.0


def test_bounds_mean_what_the_inequalities_say() -> None:
    """Just inside κ_max, (2.2) holds at every pose; just outside, it fails at the binding pose."""
    robot = load_robot("ballu2")
    result = admissible_kappa(robot)
    theta, incl = result.binding_ss
    m_p, g = robot.pelvis_mass_with_counterweight_kg, robot.gravity_m_per_s2
    for factor, sinks in ((0.999, True), (1.001, False)):
        kappa_nmm = result.kappa_max_nm_per_rad * factor / robot.knees.spring_stiffness_nm_per_rad * 0.1409
        r = robot.with_overrides({"knees.spring_stiffness_nmm_per_deg": kappa_nmm})
        f = pelvis_force_for_robot(r, theta, np.pi / 2 - incl)
        single_support = f.vertical_n - (m_p + r.leg_mass_kg) * g + r.net_buoyancy_n
        assert (single_support < 0) == sinks
    # (2.1): with no spring at all the pelvis still rises in double support: buoyancy carries the pelvis.
    assert (m_p * g - robot.net_buoyancy_n) / N_PER_GF == pytest.approx(-45.0)


@pytest.mark.parametrize("override", [{"feet.mass_kg": "+16.5%"}, {"pelvis.mass_kg": "+6.4%"}])
def test_heavier_robots_sink_more_easily(override: dict) -> None:
    """§4.6.2.1: "with heavier feet or pelvis, the body would be easier to sink down" — (2.2) admits more."""
    nominal = admissible_kappa(load_robot("ballu2"))
    heavy = admissible_kappa(load_robot("ballu2", override))
    assert heavy.kappa_max_nm_per_rad > nominal.kappa_max_nm_per_rad
    assert heavy.margin_ss_gf > nominal.margin_ss_gf
