"""The ``online-trav`` command.

Every command takes ``--config FILE`` and ``--set dotted.key=value``; commands that read a
source take ``--start/--stop/--stride``; commands that produce figures print them and write
``summary.json`` to ``--out``. User errors end with one ``error:`` line and exit code 2.
Each module below registers its commands on ``app``, in the order ``--help`` lists them.
"""

from online_trav.cli import info, stream, offline, node  # noqa: F401, I001 (the order of --help)
from online_trav.cli.app import app, user_errors

__all__ = ["app", "main", "user_errors"]


def main() -> None:
    app()
