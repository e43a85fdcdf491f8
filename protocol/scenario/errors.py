"""The one error the scenario loader raises."""

from __future__ import annotations

from protocol.errors import InputError


class ScenarioError(InputError):
    """A scenario problem: ``key`` is the dotted path of the offending key ('' for the file).
    ``limit``, where a range was broken, says the range in a few characters (``> 0``,
    ``0..1``, ``>= 6.0``): what a parameter refusal's STATUSTEXT has room for."""

    def __init__(self, key: str, problem: str, source: str = "", *, limit: str = "") -> None:
        self.key = key
        self.problem = problem
        self.source = source
        self.limit = limit
        super().__init__(self.line())

    def line(self) -> str:
        """The one-line message: ``FILE: KEY: PROBLEM``."""
        parts = [p for p in (self.source, self.key, self.problem) if p]
        return ": ".join(parts)

    def located(self, source: str) -> ScenarioError:
        """The same error, attributed to a file."""
        return ScenarioError(self.key, self.problem, source, limit=self.limit)
