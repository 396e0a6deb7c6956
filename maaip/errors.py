"""Errors the CLI reports as one line with exit code 2 (bad input, not a bug)."""


class MaaipError(Exception):
    """A problem with the user's input; the message names the file and the problem."""
