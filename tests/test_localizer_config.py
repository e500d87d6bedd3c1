"""Localizer settings from TOML: tables mirror the dataclasses; mistakes are named."""

from __future__ import annotations

import pytest

from bimloc.core.errors import BimlocError
from bimloc.localizer.config import load_config


def test_toml_overrides_nested_settings(tmp_path) -> None:
    p = tmp_path / "loc.toml"
    p.write_text("query_radius = 6.0\n[horizon]\nobjects = 5\n[odometry_scale]\nenabled = false\n")
    cfg = load_config(p)
    assert cfg.query_radius == 6.0 and cfg.horizon.objects == 5 and not cfg.odometry_scale.enabled
    assert cfg.extract.min_points == 8  # untouched defaults stay


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[horizon]\nobjectz = 3\n", "horizon.objectz: unknown setting"),
        ("query_radius = 'far'\n", "query_radius: expected a number"),
        ("horizon = 3\n", "horizon: expected a table"),
        ("query_radius = \n", "not valid TOML"),
    ],
)
def test_bad_settings_are_named(tmp_path, text: str, message: str) -> None:
    p = tmp_path / "loc.toml"
    p.write_text(text)
    with pytest.raises(BimlocError, match=message.replace(".", r"\.").replace("'", "'")):
        load_config(p)
