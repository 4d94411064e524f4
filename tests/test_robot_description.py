"""Loading robot description files: the shipped robot, user files, and one-line errors."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pytest

from safety_core.kinematics import RobotModel
from safety_core.robot_description import load_robot_description, nominal_robot_description
from safety_core.validation import ConfigError

NOMINAL_TEXT = (resources.files("safety_core") / "data" / "nominal_robot.toml").read_text("utf-8")


def test_nominal_description_has_spec_numbers() -> None:
    robot = nominal_robot_description()
    assert robot.unit_spacing_m == pytest.approx(0.017)
    assert robot.needle.operative_length_m == pytest.approx(0.030)
    assert [m.lower_m for m in robot.motors] == [-0.015] * 4 + [0.0]
    assert [m.upper_m for m in robot.motors] == [0.015] * 4 + [0.025]
    assert all(m.unloaded_speed_m_s == 0.010 and m.stall_force_n == 1.5 for m in robot.motors)
    assert all(m.encoder_resolution_m == 5e-8 for m in robot.motors)
    tip_beyond_slider = -robot.needle.tip_m[2]
    assert tip_beyond_slider == pytest.approx(0.097)


def test_user_file_loads_and_builds_a_model(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(NOMINAL_TEXT.replace("unit_spacing_m = 0.017", "unit_spacing_m = 0.018"))
    robot = load_robot_description(path)
    assert robot.unit_spacing_m == 0.018
    assert robot.source == str(path)
    assert RobotModel(robot).transmission.unit_spacing_m == 0.018


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("unit_spacing_m = 0.017", "unit_spacing_m = -0.017", "transmission.unit_spacing_m"),
        ("unit_spacing_m = 0.017", "unit_spacing_m = 'wide'", "transmission.unit_spacing_m"),
        ("unit_spacing_m = 0.017", "unit_spacing_mm = 17", "transmission.unit_spacing_mm"),
        ('kind = "revolute"', 'kind = "spherical"', "joints[1].kind"),
        ("stall_force_n = 1.5", "stall_force_n = 0.0", "motors[0].stall_force_n"),
        ("lower = -0.7854", "lower = 0.9", "joints[1].upper"),
        ("axis = [1.0, 0.0, 0.0]", "axis = [2.0, 0.0, 0.0]", "joints[0].axis"),
        ("axis = [1.0, 0.0, 0.0]", "axis = [1.0, 0.0]", "joints[0].axis"),
        ("q = [0.0, 0.0, 0.0, 0.0, 0.005]", "q = [0.0, 0.0, 0.0, 0.0, 0.5]", "home.q[4]"),
        ("schema_version = 1", "schema_version = 2", "schema_version"),
        ("tip_m = [0.0, 0.0, -0.097]", "tip_m = [0.0, 0.0, -0.067]", "needle.base_m"),
        ('name = "q3"', 'name = "q1"', "joints"),
        ('name = "M2"', 'name = "M1"', "motors"),
        ("lower = -0.015\nupper = 0.015", "lower = -1.0\nupper = 1.0", "joints[0].lower"),
    ],
)
def test_bad_values_name_file_and_field(tmp_path: Path, old: str, new: str, field: str) -> None:
    assert old in NOMINAL_TEXT
    path = tmp_path / "robot.toml"
    path.write_text(NOMINAL_TEXT.replace(old, new, 1))
    with pytest.raises(ConfigError) as caught:
        load_robot_description(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: {field}: "), message
    assert "\n" not in message


def test_wrong_joint_kind_order_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(NOMINAL_TEXT.replace('kind = "prismatic"', 'kind = "revolute"', 1))
    with pytest.raises(ConfigError, match=r"joints\[0\]\.kind: must be 'prismatic'"):
        load_robot_description(path)


def test_missing_file_and_bad_toml_are_one_line(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read robot description"):
        load_robot_description(tmp_path / "absent.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("name = [unclosed")
    with pytest.raises(ConfigError, match="not valid TOML") as caught:
        load_robot_description(broken)
    assert str(caught.value).startswith(str(broken))


def test_missing_required_key(tmp_path: Path) -> None:
    path = tmp_path / "robot.toml"
    path.write_text(NOMINAL_TEXT.replace("[home]\nq = [0.0, 0.0, 0.0, 0.0, 0.005]\n", ""))
    with pytest.raises(ConfigError, match=r"robot\.toml: home: is required"):
        load_robot_description(path)


def test_singular_chain_is_refused_when_the_model_is_built(tmp_path: Path) -> None:
    """q3 along x like q1: two identical translations, rank 4."""
    text = NOMINAL_TEXT.replace(
        'name = "q3"\nkind = "prismatic"\naxis = [0.0, 1.0, 0.0]',
        'name = "q3"\nkind = "prismatic"\naxis = [1.0, 0.0, 0.0]',
    )
    assert text != NOMINAL_TEXT
    path = tmp_path / "robot.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"robot\.toml: joints: the chain is singular"):
        RobotModel(load_robot_description(path))
