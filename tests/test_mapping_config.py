"""The mapping layer's TOML config: tables per section, unknown names refused in one line."""

from __future__ import annotations

from pathlib import Path

import pytest

from bimloc.core.errors import BimlocError
from bimloc.mapping.config import MappingConfig


def test_toml_overrides_and_keeps_defaults(tmp_path: Path) -> None:
    p = tmp_path / "m.toml"
    p.write_text("[slam]\nloop_radius = 6.0\nlocal_search = [1.0, 0.5]\n[compare]\ntolerance = 0.04\n")
    cfg = MappingConfig.from_toml(p)
    assert cfg.slam.loop_radius == 6.0 and cfg.slam.local_search == (1.0, 0.5)
    assert cfg.compare.tolerance == 0.04 and cfg.grid == MappingConfig().grid


@pytest.mark.parametrize(
    "text, msg",
    [
        ("[slam]\nnope = 1\n", "unknown setting slam.nope"),
        ("[x]\na = 1\n", "unknown config table"),
        ("[slam\n", "cannot read"),
    ],
)
def test_bad_toml(tmp_path: Path, text: str, msg: str) -> None:
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(BimlocError, match=msg):
        MappingConfig.from_toml(p)
