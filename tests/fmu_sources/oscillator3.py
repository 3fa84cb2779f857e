"""A damped oscillator as an FMI 3 co-simulation FMU (pythonfmu3): a third-party-style unit for tests.

x'' = (F - c x' - k x) / m, stepped by symplectic Euler in substeps; output x and v, input F.
"""

from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Variability, Float64


class Oscillator3(Fmi3Slave):
    description = "damped oscillator, FMI 3"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time, self.k, self.c, self.m, self.F = 0.0, 40.0, 0.4, 1.0, 0.0
        self.x, self.v = 1.0, 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        for name in ("k", "c", "m"):
            self.register_variable(Float64(name, causality=Fmi3Causality.parameter,
                                           variability=Fmi3Variability.tunable))
        self.register_variable(Float64("F", causality=Fmi3Causality.input))
        self.register_variable(Float64("x", causality=Fmi3Causality.output))
        self.register_variable(Float64("v", causality=Fmi3Causality.output))

    def do_step(self, current_time, step_size):
        n = 10
        h = step_size / n
        for _ in range(n):
            self.v += h * (self.F - self.c * self.v - self.k * self.x) / self.m
            self.x += h * self.v
        self.time = current_time + step_size
        return True
