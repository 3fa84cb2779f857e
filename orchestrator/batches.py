"""The master's batches: the links from one source to one target moved with one get and one set, gated
by a port's version where they move only with it, and the prepared getters and setters that move them."""

from dataclasses import dataclass

from orchestrator.protocols import PreparesExchange
from orchestrator.system import ResolvedSystem


@dataclass
class Batch:
    """Links from one source to one target, of one type, moved with one get and one set. With a gate
    (a port's version, an Integer of the source), the gated links move only when it has changed."""

    source: str
    target: str
    vtype: str
    out_refs: list
    in_refs: list
    names: list  # output names, for error messages
    gate: int | None = None  # value reference of the Integer that must change for the gated links to move
    gated: list = None  # per link: whether the gate holds it back
    moved_at: object = None  # the gate's value when the batch last moved
    ungated: tuple = None  # (out_refs, in_refs, names) of the links that move every time
    self_gated: bool = False  # the batch is the version link alone: the gate's value is its value
    token: str | None = None  # its connection's condition, as it stands in the active set when it holds

    def freeze(self):
        keep = [i for i, g in enumerate(self.gated) if not g]
        self.ungated = tuple([x[i] for i in keep] for x in (self.out_refs, self.in_refs, self.names))
        self.self_gated = self.out_refs == [self.gate]


def prepared(slave, kind: str, vtype: str, refs: list):
    """``slave``'s prepared ``getter`` (-> values) or ``setter`` (values ->) of ``refs``, where it offers
    them (FmuSlave: ctypes buffers built once), else one made of its get_values or set_values."""
    if isinstance(slave, PreparesExchange):
        return getattr(slave, kind)(vtype, refs)
    if kind == "getter":
        return lambda: slave.get_values(vtype, refs)
    return lambda values: slave.set_values(vtype, refs, values)


def condition_token(condition) -> str | None:
    """How a connection's condition stands in the master's active set (beside the units) while it holds."""
    return None if condition is None else "?" + str(condition).replace(" ", "")


def batches_of(system: ResolvedSystem) -> list[Batch]:
    """The links grouped into batches, in the links' (dependency) order. A link joins the last batch
    of its source, target and type unless an input of its source was set since (its value may follow
    from it) or the batch has another gate."""
    out = []
    for link in system.links:
        gate = link.gate.value_reference if link.gate is not None else None
        key = (link.source, link.target, link.output.type)
        token = condition_token(link.condition)
        b = None
        for k in range(len(out) - 1, -1, -1):
            if out[k].target == link.source:
                break
            if ((out[k].source, out[k].target, out[k].vtype) == key and out[k].token == token
                    and (gate is None or out[k].gate in (None, gate))):
                b = out[k]
                break
        if b is None:
            b = Batch(*key, [], [], [], gate, [], token=token)
            out.append(b)
        b.gate = b.gate if gate is None else gate
        b.out_refs.append(link.output.value_reference)
        b.in_refs.append(link.input.value_reference)
        b.names.append(link.output.name)
        b.gated.append(gate is not None)
    for b in out:
        b.freeze()
    return out
