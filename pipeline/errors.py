"""The one error type the CLI turns into a one-line message and exit status 2 (a leaf)."""


class InputError(ValueError):
    """Bad input from the user (a file, a key, an option, a broken simulation file): the message
    is one line naming the file or option, the key and the reason."""
