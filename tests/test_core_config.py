"""The one configuration loader: defaults < bimloc.toml's table < --config file; wrong keys and
types are one-line errors naming the file and the key; a run's settings round-trip."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from bimloc.core import config
from bimloc.core.errors import BimlocError
from bimloc.localizer.config import LocalizerConfig, load_config
from bimloc.sim.config import SimConfig
from bimloc.sim.config import load_config as load_sim


@dataclass(frozen=True)
class Inner:
    gate: float = 0.5  # m
    mode: Literal["fast", "exact"] = "fast"


@dataclass(frozen=True)
class Outer:
    radius: float = 6.0  # m
    limit: int | None = None
    pair: tuple[float, float] = (1.0, 2.0)
    inner: Inner = field(default_factory=Inner)


@pytest.fixture(autouse=True)
def no_root_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("BIMLOC_CONFIG", raising=False)


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_root_table_then_command_file(tmp_path: Path) -> None:
    write(tmp_path / "bimloc.toml", "[outer]\nradius = 3\n[outer.inner]\nmode = 'exact'\n[other]\nx = 1\n")
    assert config.load(Outer, "outer") == Outer(radius=3.0, inner=Inner(mode="exact"))
    given = write(tmp_path / "run.toml", "pair = [4, 5]\n[inner]\ngate = 0.1\n")
    cfg = config.load(Outer, "outer", given)
    assert cfg == Outer(radius=3.0, pair=(4.0, 5.0), inner=Inner(gate=0.1, mode="exact"))
    shaped_like_root = write(tmp_path / "root-like.toml", "[outer]\nlimit = 7\n[sim]\nseed = 1\n")
    assert config.load(Outer, "outer", shaped_like_root).limit == 7


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("radiuss = 1\n", "radiuss: unknown setting"),
        ("radius = 'far'\n", "radius: expected a number, got 'far'"),
        ("pair = [1]\n", "pair: expected a list of 2 values"),
        ("[inner]\nmode = 'slow'\n", "inner.mode: expected one of 'fast', 'exact', got 'slow'"),
        ("limit = 1.5\n", "limit: expected int"),
        ("inner = 3\n", "inner: expected a table"),
        ("radius = \n", "not valid TOML"),
    ],
)
def test_mistakes_are_one_line_naming_file_and_key(tmp_path: Path, text: str, message: str) -> None:
    p = write(tmp_path / "bad.toml", text)
    with pytest.raises(BimlocError) as err:
        config.load(Outer, "outer", p)
    assert str(err.value).startswith(f"{p}: ") and message in str(err.value) and "\n" not in str(err.value)


def test_a_mistake_in_the_root_file_names_its_table(tmp_path: Path) -> None:
    root = write(tmp_path / "bimloc.toml", "[localizer.horizon]\nobjects = 'three'\n")
    with pytest.raises(BimlocError, match=r"bimloc\.toml: localizer\.horizon\.objects: expected an integer"):
        load_config()
    root.write_text("[localizer]\nquery_radius = 12.0\n")
    assert load_config().query_radius == 12.0 and load_config(None).horizon == LocalizerConfig().horizon


def test_missing_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(BimlocError, match="config file not found"):
        config.load(Outer, "outer", tmp_path / "nope.toml")


def test_the_settings_a_run_used_read_back_equal(tmp_path: Path) -> None:
    cfg = load_sim(Path(__file__).resolve().parents[1] / "examples" / "scenario.toml")
    out = config.write_used(cfg, config.used_path(tmp_path / "run.bag"))
    assert out.name == "run.config.toml"
    assert load_sim(out) == cfg != SimConfig()
    loc = LocalizerConfig()
    assert load_config(config.write_used(loc, tmp_path / "loc.toml")) == loc
