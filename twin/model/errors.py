"""User-facing errors: one line that names the problem and the fix."""

from __future__ import annotations


class UavTwinError(Exception):
    """Bad input from a user (file, flag, packet).

    The CLI prints ``str(err)`` as a single line and exits with status 2; no traceback.
    Line breaks inside the message (e.g. from a user's key or value) are escaped.
    """

    def __init__(self, message: object = "") -> None:
        text = str(message)
        super().__init__(text.replace("\r", "\\r").replace("\n", "\\n"))


class VehicleFailureError(UavTwinError):
    """A link or vehicle failed (it did not answer, or not in time): not bad input.

    The CLI prints it as one line and exits with :attr:`exit_code` (3), the status of a link or
    vehicle failure; bad input keeps status 2."""

    exit_code = 3


class ScenarioError(UavTwinError):
    """A scenario file or value is invalid."""


class PlanError(UavTwinError):
    """A plan or mapping document is invalid.

    ``problems`` holds every problem found; ``str()`` is a single line: the first problem
    and how many more there are.
    """

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = list(problems)
        first = self.problems[0] if self.problems else "invalid"
        more = len(self.problems) - 1
        tail = f" (and {more} more problem{'s' if more > 1 else ''})" if more > 0 else ""
        super().__init__(f"{source}: {first}{tail}")
