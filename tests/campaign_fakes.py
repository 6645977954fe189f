"""A campaign executor that runs in the test's own process, and a fake run: the
orchestration (folder, lock, retries, failures, exit status, full disk) tested in
milliseconds, without simulating or spawning."""

import numpy as np

from drake_fdi.campaign.draws import run_spec
from drake_fdi.campaign.executors import Executor
from drake_fdi.campaign.records import FaultRecord, RunRecord
from drake_fdi.campaign.worker import _campaign
from drake_fdi.diagnosis import Diagnosis, Status

LABELS = ("J1-f1", "J1-f2", "J2-f1", "J2-f2")

SHORT = """\
runs: {runs}
nominal_share: 0.5
faults: {{efficiency: [0.3, 0.3]}}
onset: [0.3, 0.5]
seed: 4
base:
  duration: 1.5
  monitor: {{floor: 0.05, isolator: {{horizon: 0.5}}}}
"""


def fake_run(text, index, base, *, fail=()):
    """The record simulate_run would return for a monitor that is always right (run
    ``index`` fails if it is in ``fail``)."""
    config, identity = _campaign(text, base)
    spec = run_spec(config, index)
    if index in fail:
        return RunRecord(
            index=index, status="failed", campaign=identity, error="SimulationError: boom"
        )
    t = np.arange(0.0, spec.duration + 1e-9, 1 / 64)
    fault = spec.faults[0] if spec.faults else None
    residual = np.where(t >= fault.start, 1.0, 0.0) if fault else np.zeros_like(t)
    label = fault.label() if fault else None
    diagnosis = Diagnosis(
        detection_time=fault.start + 0.05 if fault else None,
        status=Status.ISOLATED if fault else Status.NO_FAULT,
        labels=LABELS,
        isolated=tuple(lab == label for lab in LABELS),
        magnitude=tuple(fault.size if lab == label else 0.0 for lab in LABELS),
    )
    return RunRecord(
        index=index,
        status="ok",
        campaign=identity,
        duration=spec.duration,
        seed=spec.seed,
        fault=FaultRecord(fault.kind, fault.actuator, fault.start, fault.size, label)
        if fault
        else None,
        diagnosis=diagnosis,
        residual_time=tuple(t),
        residual=tuple(residual),
        threshold=(0.5,) * len(t),
        simulation_time=0.01,
        wall_time=0.02,
    )


class InlineExecutor(Executor):
    """Runs ``run(text, index, base)`` in this process, one run per poll."""

    name = "the test's process"

    def __init__(self, run=fake_run, *, workers=1):
        self.run, self._workers, self.todo, self.submitted = run, workers, [], []
        self.closed = False

    def submit(self, function, text, todo, base):
        self.text, self.base = text, base
        self.todo = list(todo)
        self.submitted += self.todo

    def poll(self, timeout):
        if not self.todo:
            return []
        i = self.todo.pop(0)
        try:
            return [(i, self.run(self.text, i, self.base))]
        except Exception as e:  # as a worker that died
            return [(i, e)]

    @property
    def pending(self):
        return len(self.todo)

    def workers(self):
        return self._workers

    def close(self):
        self.closed = True


def inline(monkeypatch, run=fake_run, **options):
    """Makes run_campaign use an InlineExecutor; returns the list of those it made."""
    made = []

    def open_executor(**kwargs):
        executor = InlineExecutor(run, **options)
        made.append(executor)
        return executor

    monkeypatch.setattr("drake_fdi.campaign.run.open_executor", open_executor)
    return made
