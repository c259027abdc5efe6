"""One module per ``rigidseg`` subcommand."""
