"""The trivial unit of the master-overhead benchmark (pythonfmu, FMI 2): y = k u."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Gain2(Fmi2Slave):
    description = "y = k u"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.y, self.k = 1.0, 0.0, 1.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y = self.k * self.u
        return True
