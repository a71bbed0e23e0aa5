"""bcbf from Python: the backup-CBF safety filter for timed reach-avoid tasks, its runs and its monitor.

The task language, the scenario files and every result are those of the ``bcbf`` command
(docs/task-language.md, docs/scenario.md): ``bcbf.run`` gives the same ``summary.json`` as
``bcbf run``, ``bcbf.monitor`` the same verdict as ``bcbf monitor --json``.

>>> import bcbf
>>> scenario = bcbf.Scenario.paper()
>>> result = bcbf.run(scenario)
>>> result.satisfied
True
"""

from ._bcbf import (
    RunResult,
    SafetyFilter,
    Scenario,
    ScenarioError,
    SweepResult,
    TaskError,
    __version__,
    monitor,
    parse_task,
    run,
    sweep,
)

__all__ = [
    "RunResult",
    "SafetyFilter",
    "Scenario",
    "ScenarioError",
    "SweepResult",
    "TaskError",
    "__version__",
    "monitor",
    "parse_task",
    "run",
    "sweep",
]
