"""Sub-commands of the `gatedepth` CLI (see gatedepth.cli.COMMANDS)."""
