"""What a network is asked to answer. Every layer asks the task object what it needs to know (how
many views the network reads, what the answer is called and measured in, which ground truth and
meter score it, whether a photometric loss exists for it) instead of comparing task names.

Results keep two fields per scene for any task, ``epe`` and ``d1``: the task's error and its share
of bad pixels. :attr:`Task.metric` names what they hold (for depth: RMSE in metres and 1 - delta1),
and every results file records it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Task:
    name: str
    output: str             # what the network answers: disparity | depth
    unit: str               # of the answer and of its error: px | m
    error: str              # the error results store under "epe"
    bad: str                # the share of bad pixels results store under "d1"
    views: int              # the images the network reads: both, or the left alone
    target: str             # the batch key of its ground truth, and of that ground truth's validity mask
    valid: str
    scales_with_width: bool  # the answer of a pair resized by s is s times the answer (disparity, not depth)
    photometric: bool       # the answer warps one view onto the other: a self-supervised loss, --refine,
                            # online adaptation and a classical (SGBM) row exist

    @property
    def metric(self) -> dict[str, str]:
        """What a results file's ``epe`` and ``d1`` hold, in words."""
        return {"epe": f"{self.error} ({self.unit})", "d1": f"{self.bad} (share of pixels)"}

    def meter(self, max_depth: float = 80.0):
        """A fresh meter of this task's metrics."""
        from ragstereo.tasks.metrics import DepthMeter, StereoMeter

        return StereoMeter() if self.name == "stereo" else DepthMeter(max_depth)

    def ground_truth(self, batch: dict):
        """A batch's target and validity mask for this task."""
        if self.target not in batch:
            raise ValueError(f"the {self.name} task needs {self.target} maps: these pairs have none (the synthetic "
                             "benchmarks and DrivingStereo-layout data with a depth-map-half-size folder do)")
        return batch[self.target], batch[self.valid]


STEREO = Task("stereo", "disparity", "px", "EPE", "D1", views=2, target="disparity", valid="valid",
              scales_with_width=True, photometric=True)
DEPTH = Task("depth", "depth", "m", "RMSE", "bad-δ1", views=1, target="depth", valid="depth_valid",
             scales_with_width=False, photometric=False)
TASKS = {task.name: task for task in (STEREO, DEPTH)}


def task_of(what) -> Task:
    """The task named ``what``, or the task of a network config (anything with ``.task``)."""
    name = getattr(what, "task", what)
    if name not in TASKS:
        raise ValueError(f"task must be one of {tuple(TASKS)}, got {name!r}")
    return TASKS[name]
