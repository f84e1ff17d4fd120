"""User-facing errors.

Every mistake in a user's input (a file, a key, a column, an argument) is raised as
:class:`InputError` with a message that names the file, row, column or key and says what was
expected.  The command line prints the message and exits with status 2, never a traceback.
"""


class InputError(ValueError):
    """Bad user input: the message names where and what was expected."""
