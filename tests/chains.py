"""The fast-first loop over the units without FMI, as the master runs the FMUs (shared by tests)."""

TOOL_KEYS = ("Z", "f_eq0", "f_eq1", "x", "normal", "v", "t0", "H", "version")


def hand_region_data(coarse, fine):
    fine.set_region(coarse.padded(coarse.Z), coarse.padded(coarse.f_eq0), coarse.padded(coarse.f_eq1),
                    coarse.padded(coarse.u0), coarse.t0, coarse.H, coarse.version, coarse.padded(coarse.S))


def coarse_interval(coarse, fine, n, h, device=None, tool_force=None, position=None, on_step=None, hand=True):
    """Interval n: region data down (``hand``: else the caller gave them), m fine steps (each with the
    device's substeps), port force up.

    Without a device, ``tool_force(t)`` (3,) pushes at ``position``. ``on_step(t)`` runs after each fine step.
    """
    if hand:
        hand_region_data(coarse, fine)
    m = int(round(coarse.H / h))
    for k in range(m):
        t = (n * m + k) * h
        where = device.x if device is not None else position
        port = fine.tool_outputs(where, t)
        if device is not None:
            device.set_tool(**{key: port[key] for key in TOOL_KEYS})
            for j in range(int(round(h / device.h))):
                device.step(t + j * device.h)
            force = device.force
        else:
            force = tool_force(t + h)
        fine.step(t, where, force)
        if on_step is not None:
            on_step(t + h)
    coarse.step(fine.region_force(), device.x if device is not None else None, fine.release(),
                device.force if device is not None else None)
