"""Moved to :mod:`rigidseg.cli` (one module per subcommand); these old paths go in the next release."""
