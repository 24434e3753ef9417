"""Subcommands of ``wmr``; see tuning/cli.py."""
