"""An FMI 3 unit (pythonfmu3) that asks to end the simulation: a counter that returns
terminateSimulation once its time reaches ``stop_at``, and a String output saying where it is."""

from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Variability, Float64, String
from pythonfmu3.fmi3slave import Fmi3StepResult


class Stopper3(Fmi3Slave):
    description = "asks to end the simulation at stop_at"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time, self.stop_at, self.y, self.phase = 0.0, 0.5, 0.0, "running"
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("stop_at", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.tunable))
        self.register_variable(Float64("y", causality=Fmi3Causality.output))
        self.register_variable(String("phase", causality=Fmi3Causality.output))

    def do_step(self, current_time, step_size):
        self.time = current_time + step_size
        self.y = self.time
        done = self.time >= self.stop_at - 1e-12
        self.phase = "done" if done else "running"
        return Fmi3StepResult(terminateSimulation=done)
