"""An integrator as an FMI 2 co-simulation FMU (pythonfmu): y = y0 + integral of u dt (explicit Euler)."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Integrator2(Fmi2Slave):
    description = "integrator, FMI 2"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.y, self.y0 = 0.0, 0.0, 0.0
        self.register_variable(Real("y0", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        self.y = self.y0

    def do_step(self, current_time, step_size):
        self.y += step_size * self.u
        return True
