"""`python -m armcap_cli` runs the command-line interface."""

from armcap_cli.cli import main

main()
