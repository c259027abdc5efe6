"""Errors that mean "the user's input is wrong" (as opposed to a bug).

The command line prints an :class:`InputError` as one line, without a traceback, and
exits with status 2.
"""


class InputError(ValueError):
    """Bad input: a file, frame or parameter that cannot be used, named in the message."""
