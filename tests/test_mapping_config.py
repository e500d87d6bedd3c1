"""The mapping layer's TOML config: tables per section, unknown names refused in one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from bimloc.core.errors import BimlocError
from bimloc.mapping.config import MappingConfig, load_config


def test_toml_overrides_and_keeps_defaults(tmp_path: Path) -> None:
    p = tmp_path / "m.toml"
    p.write_text("[slam]\nloop_radius = 6.0\nlocal_search = [1.0, 0.5]\n[compare]\ntolerance = 0.04\n")
    cfg = load_config(p)
    assert cfg.slam.loop_radius == 6.0 and cfg.slam.local_search == (1.0, 0.5)
    assert cfg.compare.tolerance == 0.04 and cfg.grid == MappingConfig().grid


@pytest.mark.parametrize(
    "text, msg",
    [
        ("[slam]\nnope = 1\n", "slam.nope: unknown setting"),
        ("[x]\na = 1\n", "x: unknown setting"),
        ("[slam\n", "not valid TOML"),
        ("[slam]\nloop_radius = 'far'\n", "slam.loop_radius: expected a number"),
    ],
)
def test_bad_toml(tmp_path: Path, text: str, msg: str) -> None:
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(BimlocError, match=msg):
        load_config(p)
