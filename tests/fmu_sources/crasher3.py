"""A unit whose process ends on cue, for the worker-process tests (pythonfmu3, FMI 3): y = t, and from
t >= exit_at (< 0: never) the step ends the whole process with exit code 7, as a segfaulting FMU would
take its process down."""

import os

from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Variability, Float64


class Crasher3(Fmi3Slave):
    description = "ends its process on cue"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time, self.exit_at, self.y = 0.0, -1.0, 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("exit_at", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.tunable))
        self.register_variable(Float64("y", causality=Fmi3Causality.output))

    def do_step(self, current_time, step_size):
        self.time = current_time + step_size
        if 0 <= self.exit_at <= self.time + 1e-12:
            os._exit(7)
        self.y = self.time
        return True
