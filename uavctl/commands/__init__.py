"""Subcommands of the `uavctl` CLI: each module has `configure(parser)` and `main(args)`."""
