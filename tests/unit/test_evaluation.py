import numpy as np
import torch

from ragstereo.data import formats
from ragstereo.data.records import StereoRecord
from ragstereo.nn.network import NetConfig, StereoNet
from ragstereo.train.trainer import eval_batches, evaluate


def _records(tmp_path, sizes):
    rng = np.random.default_rng(0)
    records = []
    for i, (h, w) in enumerate(sizes):
        left, right = (rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(2))
        formats.write_image(tmp_path / f"{i}_l.png", left)
        formats.write_image(tmp_path / f"{i}_r.png", right)
        formats.write_kitti_disparity(tmp_path / f"{i}_d.png", rng.uniform(0, 20, (h, w)).astype(np.float32))
        records.append(StereoRecord(tmp_path / f"{i}_l.png", tmp_path / f"{i}_r.png", tmp_path / f"{i}_d.png", "s"))
    return records


def test_batches_hold_one_size_and_keep_the_order(tmp_path):
    sizes = [(24, 36)] * 3 + [(30, 42)] * 2 + [(24, 36)]
    batches = list(eval_batches(_records(tmp_path, sizes), 2))
    assert [tuple(b["left"].shape) for b in batches] == [(2, 3, 24, 36), (1, 3, 24, 36), (2, 3, 30, 42),
                                                          (1, 3, 24, 36)]
    assert batches[2]["disparity"].shape == (2, 30, 42) and batches[2]["valid"].dtype == torch.bool


def test_evaluation_does_not_depend_on_the_batch_size(tmp_path):
    torch.manual_seed(0)
    net = StereoNet(NetConfig(maxdisp=24, feature_width=2, matching_width=2)).eval()
    records = _records(tmp_path, [(24, 36)] * 3 + [(30, 42)] * 2)
    one = evaluate(net, records, torch.device("cpu"), progress=False, batch_size=1)
    three = evaluate(net, records, torch.device("cpu"), progress=False, batch_size=3)
    assert one["images"] == three["images"] == 5
    assert abs(one["epe"] - three["epe"]) < 1e-4 and abs(one["d1"] - three["d1"]) < 1e-3


def test_routed_evaluation_runs_each_frame_through_the_path_its_router_chose(tmp_path):
    from types import SimpleNamespace

    from ragstereo.continual.evaluation import evaluate_seen
    from ragstereo.data.records import SceneSplit
    from ragstereo.continual.presets import get_preset

    records = _records(tmp_path, [(24, 36)] * 5)
    truth = [formats.read_kitti_disparity(r.disparity)[0] for r in records]

    class TwoPaths:  # path k predicts the constant k; the router sends frames whose mean is high to path 1
        context = SimpleNamespace(device=torch.device("cpu"), preset=get_preset("smoke"))

        def routers(self):
            return {"r": lambda left: (left.mean((1, 2, 3)) > means.median()).long()}

        def predict(self, left, right, k):
            return torch.full((len(left), *left.shape[2:]), float(k))

    means = torch.stack([torch.from_numpy(formats.read_image(r.left)).float().mean() for r in records])
    sent = (means > means.median()).long().tolist()
    stream = [SceneSplit("a", [], records), SceneSplit("b", [], records)]
    result = evaluate_seen(TwoPaths(), stream, learned=1, progress=False)
    for scene in (0, 1):
        expected = np.mean([np.abs(k - t).mean() for k, t in zip(sent, truth)])
        assert abs(result["routers"]["r"]["epe"][scene] - expected) < 1e-4
        assert abs(result["epe"][scene] - np.mean([np.abs(scene - t).mean() for t in truth])) < 1e-4
        assert result["routers"]["r"]["confusion"][scene] == [sent.count(0), sent.count(1)]
