"""msx servo's configuration: sections by file and --set, unknown keys refused by name, a resolved config reads back."""

from __future__ import annotations

import math

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from magsuture.control.controller import ControllerConfig
from magsuture.errors import ConfigError, InputError
from magsuture.servo.config import SECTIONS, ServoConfig, parse_overrides, read_servo_config
from magsuture.servo.safety import SafetyConfig


def test_the_defaults_are_the_classes_defaults_and_an_empty_file_is_a_complete_config(tmp_path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert read_servo_config(empty) == read_servo_config(None) == ServoConfig()
    assert ServoConfig().controller == ControllerConfig() and ServoConfig().safety == SafetyConfig()


def test_set_overrides_the_file_one_key_at_a_time(tmp_path):
    path = tmp_path / "servo.yaml"
    path.write_text(yaml.safe_dump({"controller": {"gain_per_s": 1.0, "integral_gain_per_s2": 0.0}, "safety": {"max_carry_mm": 2.0}}))
    config = read_servo_config(path, ["controller.gain_per_s=3", "safety.max_carry_mm=null", "loop.realtime=true"])
    assert config.controller.gain_per_s == 3.0 and config.controller.integral_gain_per_s2 == 0.0  # the file's, kept
    assert config.safety.max_carry_mm is None and config.loop.realtime is True


def test_values_are_read_as_yaml_scalars():
    assert parse_overrides(["a.b=2", "a.c=null", "a.d=false", "a.e=text", "a.f=[1, 2]"]) == {
        "a": {"b": 2, "c": None, "d": False, "e": "text", "f": [1, 2]}}
    # PyYAML reads 1e-3 as a string; the field's type takes it as the number a person meant.
    assert read_servo_config(None, ["controller.gain_per_s=1e-3"]).controller.gain_per_s == pytest.approx(1e-3)


@pytest.mark.parametrize("pairs,words", [
    (["controller.gian_per_s=1"], "gian_per_s"),
    (["contoller.gain_per_s=1"], "contoller"),
    (["gain_per_s=1"], "expected SECTION.KEY=VALUE"),
    (["controller.gain_per_s"], "expected SECTION.KEY=VALUE"),
    (["controller.gain_per_s=fast"], "gain_per_s must be a number"),
    (["safety.stale_timeout_s=inf"], "stale_timeout_s"),
    (["localizer.no_such_option=1"], "no_such_option"),
    (["sim.plant=wobbly"], "finite or ideal"),
])
def test_a_wrong_key_or_value_is_refused_by_name(pairs, words):
    with pytest.raises(InputError, match=words):
        read_servo_config(None, pairs)


def test_a_file_that_is_not_sections_is_refused_naming_it(tmp_path):
    path = tmp_path / "servo.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(InputError, match=f"{path}: expected a mapping of sections"):
        read_servo_config(path)
    path.write_text("safety: 3\n")
    with pytest.raises(ConfigError, match="safety must be a mapping"):
        read_servo_config(path)
    with pytest.raises(InputError, match="no such file"):
        read_servo_config(tmp_path / "missing.yaml")


def test_holds_are_off_without_an_acquisition_instead_of_an_error():
    config = read_servo_config(None, ["safety.acquire_frames=0"])
    assert config.safety.acquire_frames == 0 and config.safety.recover_attempts == 3  # the loop takes no hold (test_servo_loop)


_finite = st.floats(min_value=0.01, max_value=50, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(gain=_finite, carry=st.one_of(st.none(), _finite), rate=st.floats(min_value=1, max_value=1000), realtime=st.booleans())
def test_a_resolved_config_reads_back_as_itself(gain, carry, rate, realtime):
    config = ServoConfig.from_mapping({"controller": {"gain_per_s": gain}, "safety": {"max_carry_mm": carry},
                                       "loop": {"rate_hz": rate, "realtime": realtime}, "localizer": {"bar_search_below_mm": 20.5}})
    again = ServoConfig.from_mapping(yaml.safe_load(yaml.safe_dump(config.to_dict())))
    assert again == config
    assert set(config.to_dict()) == {*SECTIONS, "localizer"}
    assert math.isclose(again.controller.gain_per_s, gain)
