"""Type stubs of bcbf's extension module (the signatures of the package's public API)."""

from collections.abc import Mapping, Sequence
from os import PathLike
from typing import Any, Optional, Union

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
Overrides = Mapping[str, Any]

class TaskError(ValueError):
    """An error in task-language text; ``line`` and ``column`` (1-based, in characters) locate it."""

    line: int
    column: int

class ScenarioError(ValueError):
    """An invalid scenario or sweep file: its TOML, a field's value or an override, named in the message."""

class Scenario:
    """A loaded, validated scenario (a TOML file as ``bcbf run`` reads it)."""

    @staticmethod
    def from_file(path: Union[str, PathLike[str]], overrides: Optional[Overrides] = None) -> Scenario:
        """Loads a scenario file; ``overrides`` maps dotted keys (as ``--set`` takes them) to values."""
    @staticmethod
    def from_toml(text: str, overrides: Optional[Overrides] = None) -> Scenario:
        """Loads a scenario from TOML text, with ``overrides`` as for ``from_file``."""
    @staticmethod
    def paper(overrides: Optional[Overrides] = None) -> Scenario:
        """The built-in paper scenario (what ``bcbf run`` runs without a file)."""
    def check(self) -> dict[str, Any]:
        """What ``bcbf check`` prints, as a dict (task, parts, schedules, warnings)."""
    def to_toml(self) -> str:
        """The complete scenario as TOML; loading it gives this scenario again."""
    def reference(self, t: float, x: ArrayLike) -> npt.NDArray[np.float64]:
        """The scenario's reference input ``u_ref(t, x)``."""
    @property
    def name(self) -> str: ...
    @property
    def task(self) -> str:
        """The task in the task language's canonical form."""
    @property
    def state_names(self) -> list[str]: ...
    @property
    def input_names(self) -> list[str]: ...
    @property
    def dt(self) -> float:
        """The control period (s)."""
    @property
    def duration(self) -> float:
        """The simulated time (s)."""
    @property
    def substeps(self) -> int:
        """Plant integration steps (and monitor samples) per control period."""
    @property
    def initial_state(self) -> npt.NDArray[np.float64]: ...
    @property
    def input_bounds(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(lower, upper)."""

class RunResult:
    """What ``bcbf.run`` returns."""

    satisfied: bool
    robustness: Optional[float]
    summary: dict[str, Any]
    """The content of ``summary.json``."""
    trajectory: dict[str, npt.NDArray[Any]]
    """``trajectory.csv`` as 1-D arrays keyed by column."""
    samples: dict[str, npt.NDArray[Any]]
    """``samples.csv``: the monitor's samples."""
    steps: dict[str, npt.NDArray[Any]]
    """``steps.csv``: the filter's report per control step."""
    backups: dict[str, npt.NDArray[Any]]
    """``backups.csv``: the backup trajectories of every step."""

def run(
    scenario: Scenario, out: Optional[Union[str, PathLike[str]]] = None, plots: bool = False
) -> RunResult:
    """Simulates and verifies ``scenario`` as ``bcbf run`` does; ``out`` writes the same files."""

class SweepResult:
    """What ``bcbf.sweep`` returns."""

    all_satisfied: bool
    summary: dict[str, Any]
    """The content of the sweep's ``summary.json``."""
    runs: dict[str, npt.NDArray[Any]]
    """``runs.csv`` as 1-D arrays keyed by column, one entry per run."""

def sweep(
    file: Union[str, PathLike[str]],
    out: Union[str, PathLike[str]],
    runs: Optional[int] = None,
    seed: Optional[int] = None,
    jobs: Optional[int] = None,
    shard: Optional[tuple[int, int]] = None,
    keep_trajectories: bool = False,
    certify: bool = False,
) -> SweepResult:
    """Runs a sweep file as ``bcbf sweep FILE --out OUT`` does; writes the same files into ``out``."""

class SafetyFilter:
    """The safety filter of a scenario, for a control loop the user owns."""

    def __init__(self, scenario: Scenario) -> None: ...
    def step(
        self,
        t: float,
        x: ArrayLike,
        u_ref: ArrayLike,
        out: Optional[npt.NDArray[np.float64]] = None,
    ) -> npt.NDArray[np.float64]:
        """One control step: the filtered input for the measured state ``x`` and reference ``u_ref``
        (written into ``out`` when given)."""
    @property
    def last_report(self) -> Optional[dict[str, Any]]:
        """What the last step did (active parts, backups, QP, fallbacks, supervisor, timings in µs)."""
    def reset(self) -> None:
        """Starts again as a new filter."""
    @property
    def state_names(self) -> list[str]: ...
    @property
    def input_names(self) -> list[str]: ...

def monitor(task: str, trace: Mapping[str, ArrayLike]) -> dict[str, Any]:
    """Judges ``task`` on ``trace`` (columns including ``t``) as ``bcbf monitor --json`` does."""

def parse_task(text: str, variables: Optional[Sequence[str]] = None) -> str:
    """The task's canonical printed form; ``variables`` default to ``px, py, vx, vy``."""
