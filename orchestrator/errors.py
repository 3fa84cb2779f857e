"""One exception family for the orchestrator: problems found before t = 0, and failures during a run."""


class CosimError(Exception):
    """Base of everything the orchestrator reports to the user."""


class ScenarioError(CosimError):
    """A description, an FMU or a port that cannot be used; ``problems`` lists every one found."""

    def __init__(self, problems):
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


class SimulationError(CosimError):
    """A unit failed during the run: names the unit, the time and, where known, the variable."""


class Interrupted(SimulationError):
    """The user stopped the run (SIGINT); what was recorded is on disk."""
