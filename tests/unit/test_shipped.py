"""The shipped pretraining is one weight pool: its base network is the pool's base path, tensor for tensor."""

import torch

from ragstereo.continual.presets import get_preset
from ragstereo.core.checkpoint import load_checkpoint
from ragstereo.inference.pretrained import resolve_initialisation, shipped_base_model
from ragstereo.nn.genotype import BASE_GENOTYPE


def test_the_shipped_base_is_the_shipped_pools_base_path():
    init = resolve_initialisation("pretrained", get_preset("cpu").net)
    assert init is not None and init.pool, "the shipped supernet should be a weight pool (its paths genotypes)"
    path = init.supernet.subnet(BASE_GENOTYPE).state_dict()
    _, shipped = load_checkpoint(shipped_base_model())
    assert path.keys() == shipped.keys()
    assert all(torch.equal(path[k], v) for k, v in shipped.items())
