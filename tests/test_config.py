from dataclasses import fields
from typing import get_args

import pytest

from reflexviz.config import (METHODS, BridgeSettings, ControllerParams, Method, Preset, SensorParams, metadata,
                              parameter_range, validated, with_value)


def test_defaults_are_inside_their_ranges():
    validated(ControllerParams())
    validated(SensorParams())
    validated(SensorParams.ideal())
    validated(BridgeSettings())


def test_every_number_carries_its_label_unit_doc_and_range():
    for cls in (ControllerParams, SensorParams, BridgeSettings):
        for f in fields(cls):
            if f.type in ("float", float):
                meta = f.metadata
                assert meta["label"] and meta["doc"] and "unit" in meta and isinstance(meta["slider"], bool), f.name
                assert meta["help"].startswith(meta["label"]), f.name
    assert METHODS == get_args(Method) and metadata(ControllerParams, "method")["choices"] == METHODS
    assert metadata(ControllerParams, "closing_speed")["label"] == "V_c closing"


def test_out_of_range_and_non_finite_values_are_refused():
    with pytest.raises(ValueError, match=r"^H horizon = 5.0 is outside its range \[0.005, 2.0\] s$"):
        with_value(ControllerParams(), "horizon", 5.0)
    with pytest.raises(ValueError, match="V_c closing must be a finite number"):
        with_value(ControllerParams(), "closing_speed", float("nan"))
    with pytest.raises(ValueError, match="Method must be one of vanilla, pgd, cfgd"):
        with_value(ControllerParams(), "method", "gradient")
    assert with_value(ControllerParams(), "delta_deg", 30.0).delta_deg == 30.0
    assert parameter_range(ControllerParams, "stable_threshold_deg") == (0.5, 90.0)


def test_presets_round_trip_and_reject_bad_files(tmp_path):
    preset = Preset(with_value(ControllerParams(), "method", "pgd"), with_value(SensorParams(), "noise_m", 0.001))
    path = tmp_path / "p.toml"
    preset.save(path)
    assert Preset.load(path) == preset
    path.write_text('[controller]\nhorizon = 99.0\n')
    with pytest.raises(ValueError, match=r"p.toml: \[controller\] H horizon = 99.0 is outside"):
        Preset.load(path)
    path.write_text('[sensor]\nwobble = 1\n')
    with pytest.raises(ValueError, match="unknown sensor parameters"):
        Preset.load(path)
