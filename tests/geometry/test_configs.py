"""Geometry configs load strictly from YAML-like mappings."""

from __future__ import annotations

import pytest

from scp_wbc.config import ConfigError, from_dict
from scp_wbc.dmp import DMPConfig
from scp_wbc.mapping import MappingConfig
from scp_wbc.surface import SurfaceConfig


@pytest.mark.parametrize("cls", [SurfaceConfig, MappingConfig, DMPConfig])
def test_unknown_key_is_an_error(cls):
    with pytest.raises(ConfigError, match="geo.yaml.*bogus"):
        from_dict(cls, {"bogus": 1}, "geo.yaml")


def test_values_are_parsed_and_range_checked():
    cfg = from_dict(SurfaceConfig, {"grid": [10, 8], "outside": "raise", "d": 0.05}, "s.yaml")
    assert cfg.grid == (10, 8) and cfg.outside == "raise" and cfg.d == 0.05
    with pytest.raises(ConfigError, match="grid"):
        from_dict(SurfaceConfig, {"grid": [1, 8]}, "s.yaml")
    with pytest.raises(ConfigError, match="outside"):
        from_dict(SurfaceConfig, {"outside": "ignore"}, "s.yaml")
    with pytest.raises(ConfigError, match="lam"):
        from_dict(MappingConfig, {"lam": -1.0}, "m.yaml")
    with pytest.raises(ConfigError, match="orientation"):
        from_dict(MappingConfig, {"orientation": "mean"}, "m.yaml")
    d = from_dict(DMPConfig, {"alpha_z": 30.0, "n_steps": 64}, "d.yaml")
    assert d.beta == 7.5 and d.n_steps == 64
    with pytest.raises(ConfigError, match="n_steps"):
        from_dict(DMPConfig, {"n_steps": 2}, "d.yaml")
