"""``python -m toc_cli``: the command line (toc_cli.commands.cli)."""

from .commands.cli import main

main()
