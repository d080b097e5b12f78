"""The supervision mode as one object: which pairs a strategy reads, with which loss."""

from dataclasses import replace
from pathlib import Path

import pytest

from ragstereo.continual.supervision import Supervision
from ragstereo.data.benchmarks import Scene
from ragstereo.data.records import StereoRecord
from ragstereo.continual.presets import get_preset

SMOKE = get_preset("smoke")


def _records(scene: str, n: int, split: str) -> list[StereoRecord]:
    return [StereoRecord(Path(f"{scene}/{split}{i}_l.png"), Path(f"{scene}/{split}{i}_r.png"),
                         Path(f"{scene}/{split}{i}_d.png"), scene) for i in range(n)]


def _scene(name: str) -> Scene:
    return Scene(name, _records(name, 3, "train"), _records(name, 2, "val"), _records(name, 2, "test"))


A, B, PROXY = _scene("a"), _scene("b"), _scene("proxy")


def test_supervised_reads_the_scenes_own_labelled_pairs_with_the_supervised_loss():
    view = Supervision("supervised", SMOKE)
    assert view.train_records(A.train) == A.train and view.val_records([A, B]) == A.val + B.val
    assert view.labelled_view(A) == (A.train, A.val, None)
    assert view.train_config() == SMOKE.train and view.train_config(steps=9).steps == 9
    assert view.growth(SMOKE.growth) == SMOKE.growth
    [stage] = view.unit_stages(A, (PROXY.train, PROXY.val))
    assert (stage.key, stage.records, stage.val, stage.config) == ("train", A.train, A.val, SMOKE.train)


def test_self_mode_drops_labels_validates_on_the_proxy_and_pretrains_new_units_on_the_labelled_view():
    preset = replace(SMOKE, selfsup=replace(SMOKE.selfsup, c0=7.0, phi_ratio=0.3, pretrain_steps=5, adapt_steps=3))
    view = Supervision("self", preset, PROXY)
    assert all(r.disparity is None for r in view.train_records(A.train))
    assert [r.left for r in view.train_records(A.train)] == [r.left for r in A.train]
    assert view.val_records([A, B]) == PROXY.val
    assert view.train_config().supervision == "self" and view.train_config().steps == 3
    assert (view.growth(SMOKE.growth).c0, view.growth(SMOKE.growth).phi_ratio) == (7.0, 0.3)
    labelled = (PROXY.train[:2], PROXY.val[:1])
    proxy, adapt = view.unit_stages(A, labelled)
    assert (proxy.key, proxy.records, proxy.val, proxy.config.steps) == ("proxy", PROXY.train[:2], PROXY.val[:1], 5)
    assert proxy.config.supervision == "supervised"
    assert adapt.key == "train" and all(r.disparity is None for r in adapt.records) and adapt.config.steps == 3
    assert adapt.val == PROXY.val[:1]


def test_bad_modes_are_refused_when_resolved():
    with pytest.raises(ValueError, match="supervised or self"):
        Supervision("weak", SMOKE)
    with pytest.raises(ValueError, match="proxy"):
        Supervision("self", SMOKE)
    depth = replace(SMOKE, net=replace(SMOKE.net, task="depth"))
    with pytest.raises(ValueError, match="depth"):
        Supervision("self", depth, PROXY)
