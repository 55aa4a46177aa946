"""Exceptions that mean "the user gave us something we cannot use".

The command line turns every :class:`InputError` into one ``error: ...`` line on
stderr and exit code 2; anything else is a bug and keeps its traceback.
"""


class InputError(ValueError):
    """Bad user input: a missing or corrupt file, an impossible parameter, ..."""
