"""The one exception type that means "bad input": the CLI prints its message and exits 2."""


class UserError(Exception):
    """Bad input from the user (a scenario file, a CLI argument, a data file).

    The message is one line naming the file, the key and what is allowed.
    """


class RunError(Exception):
    """A failure while running (exit 1), e.g. a NaN in the IMU stream."""


class FlightEnded(RunError):
    """A flight flown on the navigator's estimate ended early (autopilot.flies_on: estimate): the
    navigator diverged, stopped or returned NaN, or the aircraft flew into the ground on its
    estimate. The run keeps the flight up to ``t`` and then fails with this message (exit 1)."""

    def __init__(self, t, message):
        super().__init__(message)
        self.t = t

    def __reduce__(self):
        return (FlightEnded, (self.t, str(self)))


class ScenarioError(UserError):
    """Bad input tied to a scenario key, raised by a component that does not know the scenario
    file; ``build`` adds the file's name in front: ``<file>: <key>: <message>``."""

    def __init__(self, key, message):
        super().__init__(f"{key}: {message}")
        self.key, self.message = key, message

    def __reduce__(self):            # travels intact from a child process (truth/ahead.py)
        return ScenarioError, (self.key, self.message)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread: it unwinds as Ctrl-C does (temporary output removed,
    the previous output kept); the CLI exits 143."""
