"""``python -m online_trav.cli``: the same command as ``online-trav``."""

from online_trav.cli import main

main()
