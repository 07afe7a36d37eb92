import pytest

from reflexviz.config import ControllerParams, Preset, SensorParams, parameter_range, validated, with_value


def test_defaults_are_inside_their_ranges():
    validated(ControllerParams())
    validated(SensorParams())
    validated(SensorParams.ideal())


def test_out_of_range_and_non_finite_values_are_refused():
    with pytest.raises(ValueError, match=r"horizon = 5.0 is outside its range \[0.005, 2.0\] s"):
        with_value(ControllerParams(), "horizon", 5.0)
    with pytest.raises(ValueError, match="finite"):
        with_value(ControllerParams(), "closing_speed", float("nan"))
    with pytest.raises(ValueError, match="method"):
        with_value(ControllerParams(), "method", "gradient")
    assert with_value(ControllerParams(), "delta_deg", 30.0).delta_deg == 30.0
    assert parameter_range(ControllerParams, "stable_threshold_deg") == (0.5, 90.0)


def test_presets_round_trip_and_reject_bad_files(tmp_path):
    preset = Preset(with_value(ControllerParams(), "method", "pgd"), with_value(SensorParams(), "noise_m", 0.001))
    path = tmp_path / "p.toml"
    preset.save(path)
    assert Preset.load(path) == preset
    path.write_text('[controller]\nhorizon = 99.0\n')
    with pytest.raises(ValueError, match=r"p.toml: \[controller\] horizon = 99.0 is outside"):
        Preset.load(path)
    path.write_text('[sensor]\nwobble = 1\n')
    with pytest.raises(ValueError, match="unknown sensor parameters"):
        Preset.load(path)
