"""A unit that misbehaves on cue, for fault tests (pythonfmu, FMI 2): y = u + t, then it raises at
t >= fail_at or outputs NaN from t >= nan_at (either < 0: never)."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Faulty2(Fmi2Slave):
    description = "fault injection"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.y, self.fail_at, self.nan_at = 0.0, 0.0, -1.0, -1.0
        for name in ("fail_at", "nan_at"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        t = current_time + step_size
        if 0 <= self.fail_at <= t:
            raise RuntimeError(f"injected failure at t = {t:g}")
        self.y = float("nan") if 0 <= self.nan_at <= t else self.u + t
        return True
