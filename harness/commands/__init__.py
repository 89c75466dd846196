"""One module per ``idm-harness`` subcommand (see harness/cli.py)."""
