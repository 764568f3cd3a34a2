"""``hipsim sweep``: studies over grids of seeds, noise levels, friction laws and controllers,
run in-process or on Ray (``docs/sweep.md``)."""

from experiments.sweep.runner import SweepOutcome as SweepOutcome
from experiments.sweep.runner import run_sweep as run_sweep
from experiments.sweep.spec import SpecError as SpecError
from experiments.sweep.spec import SweepSpec as SweepSpec
from experiments.sweep.spec import load_spec as load_spec
from experiments.sweep.spec import parse_spec as parse_spec
from experiments.sweep.store import read_results as read_results

__all__ = ["SpecError", "SweepOutcome", "SweepSpec", "load_spec", "parse_spec", "read_results",
           "run_sweep"]
