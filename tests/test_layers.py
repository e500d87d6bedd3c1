"""The layer contracts hold on the tree, and a deliberately wrong import breaks them."""

from __future__ import annotations

import pytest

pytest.importorskip("importlinter", reason="import-linter needs Python >= 3.11 (make lint runs it)")
from layers import lint


def test_the_tree_keeps_the_layer_order() -> None:
    assert lint() == 0


@pytest.mark.parametrize(
    ("module", "text"),
    [
        ("bimloc.core.wrong", "from bimloc.query import store\n"),  # the core imports nothing above
        ("bimloc.query.wrong", "from bimloc.localizer import pipeline\n"),  # query below the localizer
        ("bimloc.mapping.wrong", "from bimloc.localizer import replay\n"),  # siblings are independent
    ],
)
def test_a_wrong_import_breaks_the_contract(module: str, text: str) -> None:
    assert lint({module: text}) == 1
