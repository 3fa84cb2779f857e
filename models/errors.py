"""One exception family for everything the physics layer rejects.

Every error raised for bad input derives from :class:`ModelError`, so callers (the FMU facades, the
CLI) can turn it into one clear message without a traceback.
"""


class ModelError(ValueError):
    """Bad input to the physics layer: the message names the offending item."""


class MeshError(ModelError):
    """A mesh that cannot be used: unknown element type, degenerate or inverted elements."""


class MaterialError(ModelError):
    """Material or damping parameters outside their physical range."""


class LoadError(ModelError):
    """A load or prescribed value that is not finite or has the wrong shape."""
