"""``norton-cosim plot FOLDER``: the figures of a run, or the summary of a sweep, drawn again from the
folder's files."""

from pathlib import Path

from orchestrator.errors import ScenarioError
from orchestrator.figures import replot_run
from orchestrator.sweep import replot_summary


def replot(folder) -> list[Path]:
    """Every figure of a run drawn again (signals.png, rates.png, deformed.png), or a sweep's summary.png.
    Raises ScenarioError when ``folder`` is neither."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ScenarioError(f"{folder}: no such results folder")
    if (folder / "summary.csv").is_file():
        out = replot_summary(folder)
        if out is None:
            raise ScenarioError(f"{folder}: the sweep has no run that finished, so nothing to plot")
        return [out]
    if not (folder / "signals.csv").is_file():
        raise ScenarioError(f"{folder}: neither a run's results (no signals.csv) nor a sweep's (no summary.csv)")
    return replot_run(folder)
