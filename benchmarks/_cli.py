"""Benchmark helper: the command line of the benchmarks that take a list of IFC models."""

from __future__ import annotations

import argparse


def models(doc: str | None, default: list[str], where: str) -> list[str]:
    """The models named on the command line (``where`` says what a name means), else
    ``default``; ``--help`` prints ``doc`` (the script's docstring) and the usage."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "models", nargs="*", default=default, metavar="MODEL", help=f"{where} (default: %(default)s)"
    )
    return ap.parse_args().models
