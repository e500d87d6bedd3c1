"""``python -m bimloc`` is the ``bimloc`` command."""

from bimloc.cli import main

main()
