"""The one exception type for input a user can fix.

Its message is a single line that names the file, the field and the fix; the command line prints it
as it is and exits 2.
"""


class InputError(ValueError):
    """Bad input (a spec, a file, an option) described in one line a user can act on."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


class SeparationError(InputError):
    """A show or transition that cannot be made safe (the command line exits 1, not 2)."""
