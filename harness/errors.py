"""The one exception type that means "bad input": the CLI prints its message and exits 2."""


class UserError(Exception):
    """Bad input from the user (a scenario file, a CLI argument, a data file).

    The message is one line naming the file, the key and what is allowed.
    """


class RunError(Exception):
    """A failure while running (exit 1), e.g. a NaN in the IMU stream."""
