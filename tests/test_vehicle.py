"""Vehicle file loading and validation (Table A.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from bridge.cli import main
from plant.vehicle import ThrustMoments, VehicleFileError, default_vehicle_path, load_vehicle


def test_table_a1_values(vehicle):
    assert vehicle.main_body.mass == 1.70249
    assert vehicle.right_thruster.mass == vehicle.left_thruster.mass == 0.13973
    assert vehicle.load.mass == 0.09
    assert vehicle.m_total == pytest.approx(2.07195, abs=1e-12)
    assert vehicle.k_tau / vehicle.b == pytest.approx(0.017895, abs=1e-6)
    assert vehicle.beta == pytest.approx(math.radians(5.0))
    assert vehicle.l == 1.0 and vehicle.mu_gamma == 0.005
    assert vehicle.thrust_moments is ThrustMoments.PRINTED
    assert np.allclose(vehicle.limits.u_min, [0, 0, -2, -2]) and np.allclose(vehicle.limits.u_max, [15, 15, 2, 2])
    assert vehicle.main_body.inertia[0, 2] == pytest.approx(-9.51029e-6)
    assert vehicle.right_thruster.inertia[1, 2] == -vehicle.left_thruster.inertia[1, 2]


def _write(tmp_path, mutate):
    data = yaml.safe_load(default_vehicle_path().read_text())
    mutate(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


BAD = {
    "missing mass": (lambda d: d["main_body"].pop("mass"), "main_body.mass: missing"),
    "negative mass": (lambda d: d["load"].__setitem__("mass", -0.09), "load.mass: must be positive"),
    "zero rope": (lambda d: d["rope"].__setitem__("length", 0.0), "rope.length: must be positive"),
    "nan": (lambda d: d["rotors"].__setitem__("k_tau", float("nan")), "rotors.k_tau: expected a finite number"),
    "text number": (lambda d: d.__setitem__("gravity", "9.81"), "gravity: expected a number"),
    "asymmetric inertia": (
        lambda d: d["main_body"]["inertia"][0].__setitem__(1, 1e-3),
        "main_body.inertia: must be symmetric",
    ),
    "indefinite inertia": (
        lambda d: d["load"].__setitem__("inertia", [[1, 0, 0], [0, -1, 0], [0, 0, 1]]),
        "load.inertia: must be positive definite",
    ),
    "wrong shape": (
        lambda d: d["right_thruster"].__setitem__("d_B", [0, 1]),
        "right_thruster.d_B: expected shape (3,)",
    ),
    "bad moments": (
        lambda d: d["rotors"].__setitem__("thrust_moments", "approximate"),
        "rotors.thrust_moments: must be one of printed, exact",
    ),
    "bad limits": (lambda d: d["limits"].__setitem__("f_R", [15, 0]), "limits.f_R: lower bound"),
    "bad spin": (lambda d: d["rotors"].__setitem__("spin_L", 2), "rotors.spin_L: must be +1 or -1"),
    "no body": (lambda d: d.pop("body"), "body.points: missing"),
    "empty body": (lambda d: d["body"].__setitem__("points", []), "body.points: expected a non-empty list"),
    "negative radius": (
        lambda d: d["body"]["points"][1].__setitem__("radius", -0.1),
        "body.points[1].radius: must not be negative",
    ),
    "unknown body": (
        lambda d: d["body"]["points"][2].__setitem__("at", "tail"),
        "body.points[2].at: expected [x, y, z] [m] or one of main_body, right_thruster, left_thruster",
    ),
    "twice": (
        lambda d: d["body"]["points"][2].__setitem__("name", "rotor_R"),
        "body.points[2].name: 'rotor_R' is used twice",
    ),
    "B first": (lambda d: d["body"]["points"].reverse(), "body.points[0]: the first point must be B at [0, 0, 0]"),
    "typo": (lambda d: d["body"]["points"][0].__setitem__("radus", 0.1), "body.points[0].radus: unknown field"),
    "no load radius": (lambda d: d["body"].pop("load_radius"), "body.load_radius: missing"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_vehicle_files_are_refused_naming_file_and_field(tmp_path, case):
    mutate, expected = BAD[case]
    path = _write(tmp_path, mutate)
    with pytest.raises(VehicleFileError) as err:
        load_vehicle(path)
    message = str(err.value)
    assert message.startswith(f"{path}: ") and expected in message
    assert "\n" not in message


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(VehicleFileError, match="cannot read"):
        load_vehicle(tmp_path / "nope.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("main_body: [1, 2\n")
    with pytest.raises(VehicleFileError, match="not valid YAML"):
        load_vehicle(broken)
    listed = tmp_path / "list.yaml"
    listed.write_text("- 1\n- 2\n")
    with pytest.raises(VehicleFileError, match="expected a mapping"):
        load_vehicle(listed)


def test_cli_refuses_bad_vehicle_with_one_line_and_exit_2(tmp_path, capsys):
    path = _write(tmp_path, BAD["negative mass"][0])
    assert main(["trim", "--vehicle", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "load.mass" in err[0] and str(path) in err[0]


def test_body_points_are_table_a1_rotor_centres(vehicle):
    """B, the rotor centres d_C2^B, d_C3^B with 0.127 m propellers; the bounding ball about B; the load's
    ball is the solid ball of Table A.1's m_4 and I_4 (I = 2/5 m r^2)."""
    body = vehicle.body
    assert body.names == ("B", "rotor_R", "rotor_L", "load")
    assert np.array_equal(body.points[1].position_B, vehicle.right_thruster.d_B)
    assert np.array_equal(body.points[2].position_B, vehicle.left_thruster.d_B)
    assert body.radii.tolist() == [0.15, 0.127, 0.127, 0.0086]
    assert body.bounding_radius == pytest.approx(math.sqrt(0.00077**2 + 0.27761**2 + 0.05493**2) + 0.127)
    assert body.load_radius == pytest.approx(
        math.sqrt(5 * vehicle.load.inertia[0, 0] / (2 * vehicle.load.mass)), abs=1e-4
    )


def test_body_geometry_is_not_part_of_the_fingerprint(vehicle, tmp_path):
    """The body's extent changes no model, compiled code or offline set: caches stay warm."""
    path = _write(tmp_path, lambda d: d["body"]["points"][0].__setitem__("radius", 0.3))
    wider = load_vehicle(path)
    assert wider.body.points[0].radius == 0.3 and wider.fingerprint() == vehicle.fingerprint()


def test_fingerprint_changes_with_parameters(vehicle):
    assert vehicle.fingerprint() == load_vehicle().fingerprint()
    assert vehicle.fingerprint() != vehicle.with_rope_length(0.8).fingerprint()
    assert vehicle.fingerprint() != vehicle.with_thrust_moments(ThrustMoments.EXACT).fingerprint()
