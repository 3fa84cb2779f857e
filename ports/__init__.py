"""The Norton port's variables, in one place: every name, shape and role the units, the facades, the
resolver, the conformance checks and the live session use (docs/design.md, "The Norton port").

Pure Python, no numpy: the orchestrator imports it without the physics, and every FMU carries it.

A port P with n DOFs joins a provider (the slower unit, which publishes its equivalent) and a consumer.
The provider's outputs are P.Z (n x n), P.f_eq0 and P.f_eq1 (n), P.t0, P.H and the Integer P.version;
its input is P.f (n), the consumer's port force. The consumer has the same names with the causalities
swapped. An FMI 3 build declares each as one array of its shape; an FMI 2 build as scalars P.Z[i,j],
P.f_eq0[i], ... (indices from 1: ``fmi2_entry``).
"""

# --- the quantities' names -----------------------------------------------------------------------------
Z, S = "Z", "S"  # the equivalent impedance, N s/m; the provider's port spring, N/m (optional)
F_EQ0, F_EQ1 = "f_eq0", "f_eq1"  # the equivalent force line at t0 and at t0 + H, N
T0, H, VERSION = "t0", "H", "version"  # the interval the data hold for, s; changes whenever Z does
F = "f"  # the consumer's port force on the provider, N
F_EQ = "f_eq"  # (provider input, optional) the equivalent force the consumer solved its force against
U, V = "u", "v"  # the provider's port displacement and velocity at t0 (monitoring), m and m/s
N = "n"  # (Integer) the live port DOFs of a padded port
X, NORMAL, POSITION = "x", "normal", "position"  # the tool port's contact point, normal and tool tip
F_SPEC, U_FREE, HELD, B1, D = "f_spec", "u_free", "held", "B1", "D"  # pipelining (docs/design.md)

# quantity -> (shape, type, the provider's causality); a shape is "n", "nxn", "1" or a fixed length
NORTON = {
    Z: ("nxn", "Real", "output"),
    F_EQ0: ("n", "Real", "output"),
    F_EQ1: ("n", "Real", "output"),
    T0: ("1", "Real", "output"),
    H: ("1", "Real", "output"),
    VERSION: ("1", "Integer", "output"),
    F: ("n", "Real", "input"),
}
# what a port may offer beyond that, checked when it is there: the provider's port spring (a consumer
# without it sees the damper Z alone)
OPTIONAL = {S: ("nxn", "Real", "output")}
# the tool port's own: the contact point and its normal (provider outputs), the tool tip (provider input)
TOOL = {X: (3, "Real", "output"), NORMAL: (3, "Real", "output"), POSITION: (3, "Real", "input")}

# port quantities a unit's inputs may go without (they keep their start values and the unit knows they
# were never set): a provider's f_eq (docs/design.md, "A late provider") and a consumer's S (docs/design.md,
# "The port's spring")
OPTIONAL_INPUTS = frozenset({F_EQ, S})
# what a provider publishes so that its consumer can form the next interval's equivalent itself
# (docs/design.md, "Pipelining a Norton port"): moved only from a provider whose step overlaps
PIPELINED = (F_SPEC, U_FREE, HELD, B1, D)
# what changes only with Z, and so moves only when the port's version changes
WITH_THE_VERSION = frozenset({Z, S, B1, D})
# the region port's inputs a child's tool outputs depend on directly (besides the pipelining data)
REGION_FEED = (T0, H, VERSION, N, F_EQ0, F_EQ1, U, Z, S)

TOOL_PORT, REGION_PORT = "tool", "region"

# where a tool can be and where the body is (calculatedParameters, 6: lowest x, y, z then highest, m): the
# run refuses an operator's path far from the body or through it (orchestrator.rules.reach_problems)
BODY_BOX, PATH_BOX = "body.box", "operator.box"


def name(port: str, quantity: str) -> str:
    """The variable of ``quantity`` under ``port``: "region.f_eq0"."""
    return f"{port}.{quantity}"


def tool(quantity: str) -> str:
    return name(TOOL_PORT, quantity)


def region(quantity: str) -> str:
    return name(REGION_PORT, quantity)


def quantity_of(variable: str) -> str:
    """The quantity a port variable holds, without its port and FMI 2 index: "region.f_eq0[3]" -> "f_eq0"."""
    return variable.split("[", 1)[0].rpartition(".")[2]


# The tool port's provider outputs, in the order a device takes them (Z row-major first; u last, which the
# device does not take): (variable, shape, description). One block of one array on each side.
TOOL_OUTPUTS = ((tool(Z), (3, 3), "impedance at the contact point, N s/m"),
                (tool(F_EQ0), (3,), "equivalent force at t0, N"),
                (tool(F_EQ1), (3,), "equivalent force at t0 + H, N"),
                (tool(T0), (), "start of the interval the data hold for, s"),
                (tool(H), (), "length of that interval, s"),
                (tool(X), (3,), "contact point on the body, m"),
                (tool(NORMAL), (3,), "outward unit normal there"),
                (tool(V), (3,), "body velocity at the contact point, m/s"),
                (tool(U), (3,), "body displacement at the contact point, m"))
TOOL_VECTORS = (F_EQ0, F_EQ1, X, NORMAL, V, U)  # the tool outputs of 3 entries
# the tool port's provider inputs: the tool tip, its force on the body, the equivalent it was solved against
TOOL_INPUTS = ((tool(POSITION), (3,), "tool tip, m"),
               (tool(F), (3,), "force of the tool on the body, N"),
               (tool(F_EQ), (3,), "(optional) the equivalent force tool.f was solved against, N"))

OVERLAP_WAIT = "overlap.wait"  # an overlapped unit's Integer output: 1 when its next step must be waited for
FILE_PATH = "FilePath"  # the declared type of a String parameter that names a file


def fmi2_entry(variable: str, *index: int) -> str:
    """The FMI 2 scalar of an array variable's entry (indices from 1): "region.Z[2,3]"."""
    return f"{variable}[{','.join(str(i) for i in index)}]"
