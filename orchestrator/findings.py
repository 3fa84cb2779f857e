"""What the behavioural check (orchestrator.behaviour, orchestrator.seats) says of a rule: a Finding,
and the one judgement of the energy at a port that both the tool port's and the region port's rules use."""

from dataclasses import dataclass

PASS, FAIL, SKIP = "pass", "FAIL", "not checked"
ENERGY = "energy at the port"


@dataclass
class Finding:
    rule: str
    status: str
    detail: str

    def line(self) -> str:
        return f"{self.status:>11}  {self.rule}: {self.detail}"


def energy_finding(low: float, top: float, when: float, whose: str) -> Finding:
    """A unit at rest at t = 0 gives back at most what it was given: the energy it took in through the port,
    summed from the start, never falls below zero by more than 1% of its largest (``low`` its least,
    first reached at ``when`` s; ``top`` its largest, at least 0)."""
    if low < -0.01 * top - 1e-12:
        return Finding(ENERGY, FAIL, f"{whose} gave back {-low:.3g} J more than it was given (at t = {when:g} s): it "
                       "makes energy")
    return Finding(ENERGY, PASS, f"{whose} took in up to {top:.3g} J and never gave back more than it took")
