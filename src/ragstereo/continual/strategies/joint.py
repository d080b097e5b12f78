"""Joint training: one base network trained on every scene's training data at once.

The ideal reference of the paper: it sees all data, so it is not continual and has no backward
transfer. It trains when the last scene arrives, for as many steps as the continual methods
spend on all scenes together (steps per scene x scenes), on the shuffled union of the scenes'
training pairs, validating on the union of their held-out pairs.
"""

from __future__ import annotations

from ragstereo.continual.strategies.finetune import SingleNetwork
from ragstereo.data.benchmarks import Scene


def union(stream, split: str) -> list:
    return [r for scene in stream for r in getattr(scene, split)]


class Joint(SingleNetwork):
    name = "joint"
    tasks = ("stereo", "depth", "detection")
    sees_all_scenes = True

    def learn(self, scene: Scene, index: int) -> dict:
        self.scenes.append(scene.name)
        if index < len(self.stream) - 1:
            return {"deferred": "joint training runs when the last scene arrives"}
        self.pretrain_on_proxy(self.net)
        steps = self.view.train_config().steps * len(self.stream)
        val = self.view.val_records(self.stream)
        result = self.fit(self.net, union(self.stream, "train"), val, f"train joint ({len(self.stream)} scenes)",
                          self.seed_of("train"), steps=steps)
        self.net.eval()
        return {"val": result["val"], "steps": steps, "pairs": len(union(self.stream, "train"))}
