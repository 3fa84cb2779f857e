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


class Finished(CosimError):
    """A unit asked to end the simulation (FMI 3 terminateSimulation, FMI 2 fmi2Discard with the
    fmi2Terminated status): the run ends normally there."""

    def __init__(self, unit: str, time: float):
        self.unit, self.time = unit, time
        super().__init__(f"unit {unit} asked to end the simulation at t = {time:g} s")
