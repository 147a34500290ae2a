"""Rig: the shipped default, YAML round trips and refusals."""

from __future__ import annotations

import json
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.errors import FormatError, InputError
from magsuture.formats.common import write_yaml
from magsuture.rig import RIGS_DIR, Rig, load_rig, read_rig, rig_names, save_rig

VECTORS = Path("/work/shared/physics/test_vectors.json")
_SHARED = json.loads(VECTORS.read_text()) if VECTORS.is_file() else None


def _body(rig: Rig | None = None) -> dict:
    return (rig or Rig()).to_yaml_body()


def test_default_rig_is_shipped_and_equals_the_dataclass_defaults():
    assert "default" in rig_names()
    assert (RIGS_DIR / "default.yaml").is_file()
    rig = load_rig("default")
    assert rig == Rig()
    assert rig.n_coils == 4
    np.testing.assert_array_equal(rig.coil_axes, rig.coil_positions_m / 0.07)


@pytest.mark.skipif(_SHARED is None, reason="shared test vectors not present")
def test_default_rig_matches_the_test_vector_parameters_exactly():
    p = _SHARED["params"]
    rig = load_rig("default")
    assert rig.needle_moment_A_m2 == p["M"]
    assert rig.drag_translation_N_s_per_m == p["c_t"]
    assert rig.drag_rotation_N_m_s_per_rad == p["c_r"]
    assert rig.needle_length_m == p["ell"]
    assert rig.current_limit_A == p["I_max"]
    np.testing.assert_array_equal(rig.coil_moments_T_m3_per_A, p["m_k"])
    # the file's positions are cos/sin of multiples of 90 degrees: zero up to 1e-17 m
    np.testing.assert_allclose(rig.coil_positions_m, p["coil_pos"], rtol=0, atol=1e-16)


def test_round_trip_default_and_custom(tmp_path):
    custom = Rig(
        coil_positions_m=[[0.06, 0.01], [-0.05, 0.04], [0.0, -0.08]],
        coil_axes=[[0.0, 1.0], [-0.6, 0.8], [0.0, -1.0]],
        coil_moments_T_m3_per_A=[1.1e-7, 0.9e-7, 1.3e-7],
        coil_radius_m=0.0123,
        needle_moment_A_m2=2.2e-3,
        drag_translation_N_s_per_m=0.05,
        workspace_margin_m=0.0,
        name="three coils",
    )
    for rig in (Rig(), custom):
        path = save_rig(tmp_path / f"{rig.name}.yaml", rig)
        back = load_rig(path)
        assert back == rig
        assert read_rig(path) == rig


def test_file_is_in_millimetres_with_unit_keys(tmp_path):
    path = save_rig(tmp_path / "r.yaml", Rig())
    data = yaml.safe_load(path.read_text())
    assert data["msx_format"] == "rig" and data["msx_version"] == 1
    assert data["coil_positions_mm"][0] == [70.0, 0.0]
    assert data["needle_length_mm"] == 23.5
    assert data["dish_diameter_mm"] == 85.0
    assert data["magnet_column_length_mm"] == 21.0


@settings(max_examples=30, deadline=None)
@given(
    pos=st.lists(st.tuples(st.floats(0.03, 0.2), st.floats(-np.pi, np.pi)), min_size=2, max_size=6),
    moment=st.floats(1e-9, 1e-5),
    radius=st.floats(1e-3, 0.05),
    drag=st.floats(1e-4, 1.0),
)
def test_round_trip_random_rigs(tmp_path_factory, pos, moment, radius, drag):
    p = np.array([[r * np.cos(a), r * np.sin(a)] for r, a in pos])
    rig = Rig(coil_positions_m=p, coil_moments_T_m3_per_A=np.full(len(p), moment), coil_radius_m=radius,
              drag_translation_N_s_per_m=drag)
    path = save_rig(tmp_path_factory.mktemp("rig") / "r.yaml", rig)
    back = load_rig(path)
    for f in fields(Rig):
        a, b = getattr(rig, f.name), getattr(back, f.name)
        if isinstance(a, str):
            assert a == b
        else:
            # millimetre conversion is exact for ~98 % of doubles, within one ulp otherwise
            np.testing.assert_allclose(b, a, rtol=3e-16, atol=0)


def test_unknown_key_is_refused_by_name(tmp_path):
    body = _body()
    body["coil_radius_m"] = 0.02  # SI key instead of the file's mm key
    path = write_yaml(tmp_path / "r.yaml", "rig", 1, body)
    with pytest.raises(FormatError, match="unknown key.*coil_radius_m"):
        load_rig(path)


def test_wrong_kind_and_version_are_refused(tmp_path):
    path = write_yaml(tmp_path / "p.yaml", "path", 1, _body())
    with pytest.raises(FormatError, match="holds a 'path' file; expected a 'rig' file"):
        load_rig(path)
    path = write_yaml(tmp_path / "v.yaml", "rig", 7, _body())
    with pytest.raises(FormatError, match="version 7 is not supported"):
        load_rig(path)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("coil_positions_mm", [[70, 0, 0], [0, 70, 0]], r"'coil_positions_mm' has shape \(2, 3\); expected \(N, 2\)"),
        ("coil_axes", [[1, 0], [0, 1]], r"'coil_axes' has shape \(2, 2\); expected \(4, 2\)"),
        ("coil_moments_T_m3_per_A", [1e-7], r"'coil_moments_T_m3_per_A' has shape \(1,\); expected \(4,\)"),
        ("coil_axes", [[2, 0], [0, 1], [-1, 0], [0, -1]], "must be unit vectors"),
        ("drag_translation_N_s_per_m", -1.0, "must be a positive number"),
        ("needle_length_mm", "long", "'needle_length_mm' is not numeric"),
        ("magnet_column_length_mm", 30.0, "longer than the needle"),
        ("coil_positions_mm", [[70, 0]], "at least 2 coils"),
        ("friction_force_N", -1e-5, "'friction_force_N' must be a non-negative number"),
        ("breakaway_ratio", 0.5, "'breakaway_ratio' .* must be at least 1"),
    ],
)
def test_bad_values_are_refused(tmp_path, key, value, message):
    body = _body()
    body[key] = value
    if key == "coil_positions_mm" and len(value) == 1:
        body["coil_axes"] = [[1, 0]]
        body["coil_moments_T_m3_per_A"] = [1e-7]
    path = write_yaml(tmp_path / "r.yaml", "rig", 1, body)
    with pytest.raises(FormatError, match=message):
        load_rig(path)


def test_missing_key_is_refused(tmp_path):
    body = _body()
    del body["current_limit_A"]
    path = write_yaml(tmp_path / "r.yaml", "rig", 1, body)
    with pytest.raises(FormatError, match="missing key.*current_limit_A"):
        load_rig(path)


def test_a_rig_file_without_friction_reads_as_frictionless(tmp_path):
    # Rig files written before friction was modelled stay valid; their model is the frictionless one.
    body = _body()
    for key in ("friction_force_N", "friction_torque_N_m", "breakaway_ratio"):
        del body[key]
    rig = load_rig(write_yaml(tmp_path / "r.yaml", "rig", 1, body))
    assert rig.friction_force_N == 0.0 and rig.friction_torque_N_m == 0.0 and rig.breakaway_ratio == 1.0
    assert rig == replace(Rig(), friction_force_N=0.0, friction_torque_N_m=0.0, breakaway_ratio=1.0)


def test_unknown_shipped_name_and_missing_file():
    with pytest.raises(InputError, match="no such shipped rig; shipped: default"):
        load_rig("nonexistent")
    with pytest.raises(InputError, match="no such file"):
        load_rig("/nonexistent/rig.yaml")


def test_rig_is_frozen_and_arrays_read_only():
    rig = Rig()
    with pytest.raises(AttributeError):
        rig.current_limit_A = 5.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        rig.coil_positions_m[0, 0] = 1.0
    assert replace(rig, current_limit_A=5.0).current_limit_A == 5.0
    assert replace(rig, current_limit_A=5.0) != rig


def test_derived_quantities():
    rig = Rig()
    assert rig.dish_radius_m == pytest.approx(0.0425)
    assert rig.workspace_radius_m == pytest.approx(0.0405)
    # the finite coils' dipole constant agrees with the model's m_k to 0.03 %
    np.testing.assert_allclose(rig.finite_coil_moments_T_m3_per_A, rig.coil_moments_T_m3_per_A, rtol=5e-4)
