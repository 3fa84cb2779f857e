"""The run's recorders, observers of the master: signals.csv (a row per output interval, flushed as it
goes, so a failed run keeps what it had) and the fields' frames (fields/*.npz, VTU series) at the
visual rate; and read_signals, which reads a signals.csv back."""

import collections
import csv
import json
import sys
from pathlib import Path

import numpy as np

from orchestrator.protocols import resources_of
from orchestrator.system import elements, expand


class SignalRecorder:
    """Writes the recorded signals to CSV every ``every`` ticks, flushing as it goes. Reads each unit's
    values of one type with one call.

    ``own_time``: units on the wall clock (orchestrator.paced), whose values read at a tick belong to the
    simulated time their loop had reached, not the tick's: each gets a column ``<unit>.time`` right after
    ``time`` with that time, and its values are drawn against it."""

    def __init__(self, system, path: Path, every: int, own_time=()):
        self.every = max(1, every)
        self.columns = []  # (unit, column name): one per entry, an FMI 3 array's too
        self.groups = {}  # (unit, type) -> (value references, the columns of their values)
        recorded = {unit for unit, _ in system.description.record_signals}
        self.stamps = {}  # unit on the wall clock -> its time column
        for unit in sorted(set(own_time) & recorded):
            self.columns.append((unit, "time"))
            self.stamps[unit] = len(self.columns)
        for unit, name in system.description.record_signals:
            for n in expand(system.variables[unit], name):
                v = system.variables[unit][n]
                refs, cols = self.groups.setdefault((unit, v.type), ([], []))
                refs.append(v.value_reference)
                for entry in elements(v):
                    self.columns.append((unit, entry))
                    cols.append(len(self.columns))
        # a unit on the clock is stamped by the read of one group of its values, its Real ones where it has them:
        # read group by group, it may step between two reads, and the row's time must be its position's (the
        # last group's stamp, the Boolean contact's, put the large body's recorded slide 95 um off its own time
        # in a busy suite, where the reader can wait milliseconds between two reads)
        self._timed = {}
        for unit, vtype in self.groups:
            if unit in self.stamps and (unit not in self._timed or vtype == "Real"):
                self._timed[unit] = vtype
        units, types = {f"{u}.time": "s" for u in self.stamps}, {f"{u}.time": "Real" for u in self.stamps}
        for unit, name in system.description.record_signals:
            found = [system.variables[unit][n] for n in expand(system.variables[unit], name)]
            if found and found[0].unit:
                units[f"{unit}.{name}"] = found[0].unit
            if found:
                types[f"{unit}.{name}"] = found[0].type  # Real, Integer, Boolean, String (figures: how to draw it)
        Path(path).with_suffix(".units.json").write_text(json.dumps(units, indent=1))
        Path(path).with_suffix(".types.json").write_text(json.dumps(types, indent=1))
        self.file = open(path, "w", newline="")
        self.writer = csv.writer(self.file)
        self.writer.writerow(["time"] + [f"{u}.{name}" for u, name in self.columns])
        self.rows, self.written = 0, None  # rows written, and the tick of the last
        self._pending = collections.deque()  # [row, reads still to come] not yet written, in order

    @property
    def idle(self) -> bool:
        """Nothing to record (the header alone): the master does not call it."""
        return not self.columns

    def on_tick(self, master, tick):
        if tick % self.every:
            return
        self._write(master, tick)

    def last_row(self, master):
        """The row of the master's current tick, unless it was written: a run a unit ended between
        output points keeps where it ended."""
        if self.written != master.tick:
            self._write(master, master.tick)

    def _write(self, master, tick):
        """The row of ``tick``; a unit whose step is in flight (overlap) fills its columns when that step
        has ended, and the rows behind it wait: written in order, one coarse step late."""
        self.written = tick
        row = [master.time_of(tick)] + [""] * len(self.columns)
        entry = [row, 1]  # the row, and how many of its units' reads are still to come (1: being made)
        self._pending.append(entry)
        for (unit, vtype), (refs, cols) in self.groups.items():
            if unit in master.active:
                entry[1] += 1
                timed = self._timed.get(unit) == vtype
                master.when_settled(unit, lambda slave, unit=unit, vtype=vtype, refs=refs, cols=cols, timed=timed:
                                    self._fill(entry, cols, slave.get_values(vtype, refs),
                                               self._stamp(unit, slave) if timed else None))
        self._fill(entry, [], [])

    def _stamp(self, unit, slave):
        """(column, the time of the values just read) of a unit on the wall clock, else None."""
        col = self.stamps.get(unit)
        return None if col is None else (col, getattr(slave, "last_stamp", None))

    def _fill(self, entry, cols, values, stamp=None):
        row = entry[0]
        if stamp is not None:
            col, t = stamp
            row[col] = row[0] if t is None else t  # None: read before its loop started, at the tick's time
        for col, value in zip(cols, values):
            row[col] = value.hex() if isinstance(value, bytes) else value  # a Binary as hex digits
        entry[1] -= 1
        self._flush()

    def _flush(self):
        while self._pending and self._pending[0][1] == 0:
            self.writer.writerow(self._pending.popleft()[0])
            self.rows += 1
            if self.rows % 50 == 0:
                self.file.flush()

    def close(self):
        for row, _ in self._pending:  # rows still waiting for a unit whose step never ended (it failed)
            self.writer.writerow(row)
        self._pending.clear()
        self.file.close()


class FieldRecorder:
    """Snapshots of vector outputs (node displacements) at the visual rate, streamed to disk as they
    come: a VTU series per field whose FMU ships its mesh, and raw frames turned into <field>.npz at
    close. Memory holds only the last frame of each field."""

    def __init__(self, system, folder: Path, every: int, slaves=None):
        from orchestrator.fields import VtuSeries, field_mesh

        self.every, self.folder = max(1, every), folder
        self.fields = {f"{u}.{n}": (u, [system.variables[u][x].value_reference for x in expand(system.variables[u], n)])
                       for u, n in system.description.record_fields}
        self.sizes = {f"{u}.{n}": sum(system.variables[u][x].size for x in expand(system.variables[u], n))
                      for u, n in system.description.record_fields}  # values per frame
        folder.mkdir(parents=True, exist_ok=True)
        self.meshes, self.series, self.regions, self.cell_fields = {}, {}, {}, {}
        for u, n in system.description.record_fields:
            key = f"{u}.{n}"
            resources = resources_of((slaves or {}).get(u))
            given = system.parameters.get(u, system.description.units[u].parameters)
            mesh = None if resources is None else field_mesh(resources, n, given)
            if mesh is not None and 3 * len(mesh.points) > self.sizes[key]:
                print(f"warning: {key} has {self.sizes[key]} values, too few for the {len(mesh.points)} "
                      "nodes of its unit's mesh: recorded as numbers only (no VTU, no picture)", file=sys.stderr)
                mesh = None
            self.meshes[key] = mesh
            self.regions[key] = given.get("region_index")
            if mesh is not None:
                self.series[key] = VtuSeries(folder, key, mesh)
                # the unit's other field.<name> outputs with one entry per cell: cell data of the frames
                cells, variables = sum(len(c.data) for c in mesh.cells), system.variables[u]
                prefix = n.rsplit(".", 1)[0] + "."
                bases = {x.split("[")[0] for x in variables if x.startswith(prefix) and x.split("[")[0] != n}
                entries = {b: expand(variables, b) for b in sorted(bases)}
                self.cell_fields[key] = {b[len(prefix):]: [variables[x].value_reference for x in names]
                                         for b, names in entries.items()
                                         if sum(variables[x].size for x in names) == cells
                                         and variables[names[0]].causality == "output"}
        self.times = []
        self.raw = {k: open(folder / f"{k}.raw", "wb") for k in self.fields}
        self.last = {k: None for k in self.fields}  # the last finite frame
        self.last_time = {k: None for k in self.fields}  # and when it was taken
        self.last_cells = {k: {} for k in self.fields}  # and its cell data

    @property
    def idle(self) -> bool:
        return not self.fields

    def on_tick(self, master, tick):
        if tick % self.every:
            return
        t = master.time_of(tick)
        self.times.append(t)
        for key, (unit, refs) in self.fields.items():
            if unit in master.active:  # (a unit whose step is in flight: when it has ended, frames in order)
                master.when_settled(unit, lambda slave, key=key, refs=refs: self._frame(key, t, slave, refs))
            else:
                self._frame(key, t, None, refs)

    def _frame(self, key, t, slave, refs):
        """The frame of ``key`` at ``t`` from ``slave`` (None: the unit is inactive, a frame of NaN)."""
        values = (np.asarray(slave.get_values("Real", refs), dtype="<f8") if slave is not None
                  else np.full(self.sizes[key], np.nan))
        self.raw[key].write(values.tobytes())
        cells = {}
        if slave is not None:
            cells = {name: slave.get_values("Real", refs) for name, refs in self.cell_fields.get(key, {}).items()}
        if key in self.series:
            self.series[key].add(t, values, cells)
        if np.all(np.isfinite(values)):
            self.last[key], self.last_time[key], self.last_cells[key] = values, t, cells

    def close(self):
        for key, f in self.raw.items():
            f.close()
            raw = self.folder / f"{key}.raw"
            n = self.sizes[key]
            values = np.fromfile(raw, dtype="<f8")
            rows = min(values.size // n, len(self.times))  # a run stopped mid-tick may leave a frame short
            np.savez_compressed(self.folder / f"{key}.npz", time=np.array(self.times[:rows]),
                                values=values[: rows * n].reshape(rows, n))
            raw.unlink()
        for series in self.series.values():
            series.write_collection()


def read_signals(path) -> tuple[list, np.ndarray]:
    """(header, numbers below it as (rows, columns)) of a signals.csv; no rows gives an empty array. A
    Boolean reads as 0 or 1; text (a String's, a Binary's hex digits) and empty cells as NaN."""
    def number(cell):
        try:
            return float(cell)
        except ValueError:
            return {"True": 1.0, "False": 0.0}.get(cell, np.nan)

    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, [])
        rows = [[number(c) for c in row] for row in reader if row]
    return header, np.array(rows, dtype=float).reshape(len(rows), -1) if rows else np.empty((0, 0))
