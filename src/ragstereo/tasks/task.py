"""What a network is asked to answer. Every layer asks the task object what it needs to know (how
many views the network reads, what the answer is called and measured in, which ground truth and
meter score it, whether a photometric loss exists for it) instead of comparing task names.

Results keep two fields per scene for any task, ``epe`` and ``d1``: the task's error and its share
of bad pixels (or boxes). :attr:`Task.metric` names what they hold (for depth: RMSE in metres and
1 - delta1; for detection 100 - AP3D and 1 - AP-BEV of the first class, moderate, at the loose overlap), and every results
file records it; :attr:`Task.scores` names the further metrics a run keeps a matrix of.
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
    scores: tuple[str, ...] = ()  # the meter's further metrics, each kept as a matrix by a run

    @property
    def metric(self) -> dict[str, str]:
        """What a results file's ``epe`` and ``d1`` hold, in words."""
        return {"epe": f"{self.error} ({self.unit})", "d1": f"{self.bad} (share of pixels)"}

    def meter(self, net=None):
        """A fresh meter of this task's metrics for the network ``net`` describes (a NetConfig)."""
        from ragstereo.tasks.metrics import DepthMeter, StereoMeter

        if self.name == "detection":
            from ragstereo.tasks.centres import DetectionMeter

            return DetectionMeter(net.classes)
        return StereoMeter() if self.name == "stereo" else DepthMeter(80.0 if net is None else net.max_depth)

    def ground_truth(self, batch: dict):
        """A batch's target and validity mask for this task (for detection: the objects of each image and
        each image's projection)."""
        if self.target not in batch:
            where = ("the synthetic-objects benchmark and KITTI object layout data have them" if self.name == "detection"
                     else "the synthetic benchmarks and DrivingStereo-layout data with a depth-map-half-size folder do")
            what = "labels" if self.name == "detection" else "maps"
            raise ValueError(f"the {self.name} task needs {self.target} {what}: these pairs have none ({where})")
        return batch[self.target], batch[self.valid]


STEREO = Task("stereo", "disparity", "px", "EPE", "D1", views=2, target="disparity", valid="valid",
              scales_with_width=True, photometric=True)
DEPTH = Task("depth", "depth", "m", "RMSE", "bad-δ1", views=1, target="depth", valid="depth_valid",
             scales_with_width=False, photometric=False, scores=("rmse", "rel", "log10", "delta1", "delta2", "delta3"))
DETECTION = Task("detection", "boxes", "AP points", "100 - AP3D loose", "1 - AP-BEV loose", views=2, target="objects",
                 valid="projection", scales_with_width=False, photometric=False,
                 scores=tuple(f"ap{kind}_{level}" for kind in ("3d", "bev", "3d_loose", "bev_loose")
                              for level in ("easy", "moderate", "hard")))
TASKS = {task.name: task for task in (STEREO, DEPTH, DETECTION)}


def task_of(what) -> Task:
    """The task named ``what``, or the task of a network config (anything with ``.task``)."""
    name = getattr(what, "task", what)
    if name not in TASKS:
        raise ValueError(f"task must be one of {tuple(TASKS)}, got {name!r}")
    return TASKS[name]
