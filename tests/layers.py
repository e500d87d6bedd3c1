"""The layer contracts of ``pyproject.toml`` ([tool.importlinter]) checked on the source tree.

import-linter finds a package's modules by walking its folder, but bimloc's subpackages live in
top-level folders that ``pyproject.toml`` maps into the package (``bimloc.query`` is
``query/``). So the tree is mirrored as the installed package would look (symlinks to the
source files, in a temporary folder) and the contracts are checked there.

Run: ``.venv/bin/python tests/layers.py`` (``make test`` does).
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path

import tomllib

REPO = Path(__file__).resolve().parents[1]


def package_dirs(repo: Path = REPO) -> dict[str, Path]:
    """Package name -> source folder, from ``[tool.setuptools] package-dir``."""
    cfg = tomllib.loads((repo / "pyproject.toml").read_text())["tool"]["setuptools"]
    return {name: repo / folder for name, folder in cfg["package-dir"].items()}


def mirror(dirs: Mapping[str, Path], root: Path) -> Path:
    """Lay the packages out under ``root`` as installed (``bimloc/query/...``); returns root."""
    for name, src in dirs.items():
        dest = root.joinpath(*name.split("."))
        for f in src.rglob("*.py"):
            rel = f.relative_to(src)
            if any(part.startswith(".") or part == "__pycache__" for part in rel.parts):
                continue
            if rel.parts[0] in {n.split(".")[-1] for n in dirs if n.startswith(name + ".")}:
                continue  # a subfolder mapped as its own package
            target = dest / rel
            target.parent.mkdir(parents=True, exist_ok=True)
            if not target.exists():
                target.symlink_to(f)
    return root


def lint(extra: Mapping[str, str] | None = None, repo: Path = REPO) -> int:
    """import-linter's exit status on the mirrored tree; ``extra`` adds modules (dotted name ->
    source text), e.g. a deliberately wrong import to see the contracts catch it."""
    from importlinter.cli import lint_imports

    with tempfile.TemporaryDirectory(prefix="bimloc-layers-") as tmp:
        root = mirror(package_dirs(repo), Path(tmp))
        for name, text in (extra or {}).items():
            p = root.joinpath(*name.split(".")).with_suffix(".py")
            p.write_text(text)
        # import-linter puts the working directory first on sys.path: make that the mirror
        here = Path.cwd()
        os.chdir(root)
        sys.path.insert(0, str(root))
        saved = {k: v for k, v in sys.modules.items() if k == "bimloc" or k.startswith("bimloc.")}
        for k in saved:
            del sys.modules[k]
        try:
            return lint_imports(config_filename=str(repo / "pyproject.toml"), no_cache=True, no_logo=True)
        finally:
            os.chdir(here)
            sys.path.remove(str(root))
            for k in [k for k in sys.modules if k == "bimloc" or k.startswith("bimloc.")]:
                del sys.modules[k]
            sys.modules.update(saved)


if __name__ == "__main__":
    sys.exit(lint())
