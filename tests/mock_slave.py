"""A unit for master tests: declared variables, a step function, and a log of every call."""

from orchestrator.fmi import Variable


class MockSlave:
    """Variables by name; ``step(slave, t, h)`` updates ``values``; ``log`` records (event, unit, t, ...)."""

    def __init__(self, name, inputs=(), outputs=(), parameters=(), step=None, log=None, integer=(),
                 dependencies=None):
        self.name, self.log = name, log if log is not None else []
        self.variables = []
        for kind, names in (("input", inputs), ("output", outputs), ("parameter", parameters)):
            for n in names:
                vtype = "Integer" if n in integer else "Real"
                self.variables.append(Variable(n, vtype, kind, "discrete" if vtype == "Integer" else "continuous",
                                               len(self.variables)))
        self.by_ref = {v.value_reference: v for v in self.variables}
        self.values = {v.name: 0 for v in self.variables}
        self._step = step
        self.dependencies = dependencies or {}
        self.fixed_internal_step = None  # a float: its steps may come several to a call (orchestrator.master)

    def setup(self, start_time):
        self.log.append(("setup", self.name, start_time))

    def get_values(self, vtype, refs):
        return [self.values[self.by_ref[r].name] for r in refs]

    def set_values(self, vtype, refs, values):
        for r, v in zip(refs, values):
            self.values[self.by_ref[r].name] = v
            self.log.append(("set", self.name, self.by_ref[r].name, v))

    def do_step(self, t, h):
        self.log.append(("step", self.name, round(t, 12), round(h, 12),
                         {n: self.values[n] for n in self.values if self._is_input(n)}))
        if self._step:
            self._step(self, t, h)

    def _is_input(self, name):
        return any(v.name == name and v.causality == "input" for v in self.variables)

    def terminate(self):
        self.log.append(("terminate", self.name))
