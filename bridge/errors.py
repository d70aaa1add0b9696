"""User-facing errors: one line naming the file, field or address; the command line exits with 2."""


class UserError(Exception):
    """A mistake in what the user gave us (a file, a field, an argument, an address)."""


EXIT_USER_ERROR = 2
