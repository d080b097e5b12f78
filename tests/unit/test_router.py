"""Scene Router: the contrastive loss on known values, freezing, calibration, unknown scenes."""

import math

import pytest
import torch

from ragstereo.router.autoencoder import scene_contrastive_loss, similarity
from ragstereo.data.transforms import colour_statistics
from ragstereo.router.router import RouterConfig, SceneRouter, majority


def test_similarity_is_the_inverse_mse():
    a, b = torch.zeros(2, 4), torch.full((2, 4), 0.5)
    assert torch.allclose(similarity(a, b), torch.full((2,), 4.0))


def test_log_similarity_keeps_the_contrastive_term_alive_where_the_inverse_saturates():
    a, b = torch.zeros(2, 4), torch.full((2, 4), 0.5)
    assert torch.allclose(similarity(a, b, "log"), torch.full((2,), -math.log(0.25)), atol=1e-5)
    x = torch.zeros(1, 8)
    new = torch.full((1, 8), 0.04)   # a fitted autoencoder: MSE to its input 0.0016, inverse similarity 625
    old = [torch.full((1, 8), 0.3)]  # an old scene's reconstruction: MSE to the new one 0.0676, similarity 14.8
    # -log(exp(625/2) / (exp(625/2) + exp(14.8/2))): the term and its gradient underflow
    assert scene_contrastive_loss(x, new, old, tau=2.0).item() < 1e-30
    # -log MSE: log(1 + (0.0016 / 0.0676) ** (1 / 2)): still pushing the new reconstruction away
    want = math.log(1 + math.sqrt(0.0016 / 0.0676))
    assert scene_contrastive_loss(x, new, old, tau=2.0, kind="log").item() == pytest.approx(want, rel=1e-4)
    with pytest.raises(ValueError):
        similarity(a, b, "cosine")


def test_scene_contrastive_loss_known_values():
    x = torch.zeros(1, 2)
    new = torch.ones(1, 2)                 # sim_nn = 1 / 1
    old = [torch.full((1, 2), 0.5)]        # sim_no = 1 / 0.25 = 4
    # -log(e^(1/2) / (e^(1/2) + e^(4/2))) = log(1 + e^1.5)
    assert scene_contrastive_loss(x, new, old, tau=2.0).item() == pytest.approx(math.log1p(math.exp(1.5)), rel=1e-6)
    two = old + [torch.full((1, 2), 0.0)]  # sim_no = 1 / 1 = 1: adds e^(1/2)
    want = -math.log(math.exp(0.5) / (2 * math.exp(0.5) + math.exp(2.0)))
    assert scene_contrastive_loss(x, new, two, tau=2.0).item() == pytest.approx(want, rel=1e-6)
    assert scene_contrastive_loss(x, new, [], tau=2.0).item() == 0.0
    # a reconstruction that matches its input and is far from the old ones costs almost nothing
    assert scene_contrastive_loss(x, torch.full((1, 2), 0.01), [torch.ones(1, 2)]).item() < 1e-6


def _clusters(centres, n=40, seed=0):
    """Per scene: frames that vary along two scene-specific directions (image features are low-rank)."""
    loadings = torch.Generator().manual_seed(99)
    ways = [torch.randn(2, len(c), generator=loadings) for c in centres]
    g = torch.Generator().manual_seed(seed)
    return [c + 0.3 * torch.randn(n, 2, generator=g) @ w + 0.01 * torch.randn(n, len(c), generator=g)
            for c, w in zip(centres, ways)]


CENTRES = [torch.tensor([3.0, 0, 0, 0, 0, 0]), torch.tensor([0, 3.0, 0, 0, 0, 0]), torch.tensor([0, 0, 3.0, 0, 0, 3.0])]


@pytest.mark.parametrize("lam", [0.0, 0.1])
def test_router_routes_separable_scenes_and_freezes_old_autoencoders(lam):
    router = SceneRouter(6, RouterConfig(code=4, steps=300, lam=lam))
    train, held, test = _clusters(CENTRES, seed=0), _clusters(CENTRES, 40, seed=1), _clusters(CENTRES, 20, seed=2)
    snapshots = []
    for i, (tr, ho) in enumerate(zip(train, held)):
        router.add_scene(tr, ho, seed=i)
        snapshots.append({k: v.clone() for k, v in router.state_dict().items()})
    first = snapshots[0]
    for k, v in first.items():  # the first scene's autoencoder and the input standardisation never move
        assert torch.equal(router.state_dict()[k], v), k
    for j, frames in enumerate(test):
        route = router.route(frames)
        assert (route.scene == j).float().mean() >= 0.9
        assert route.errors.shape == (20, 3)
        assert route.unknown.float().mean() <= 0.1


def test_unknown_frames_are_flagged_but_still_routed():
    router = SceneRouter(6, RouterConfig(code=4, steps=300, unknown_z=4.0))
    for i, (tr, ho) in enumerate(zip(_clusters(CENTRES[:2]), _clusters(CENTRES[:2], 40, seed=1))):
        router.add_scene(tr, ho, seed=i)
    far = torch.tensor([[0.0, 0, 0, 6.0, -6.0, 0]])
    route = router.route(far)
    assert route.unknown.all() and route.z.min() > 4.0
    assert route.scene.item() in (0, 1)
    assert router.route(_clusters(CENTRES[:1], 20, seed=5)[0]).unknown.float().mean() <= 0.1


def test_router_description_round_trip():
    router = SceneRouter(6, RouterConfig(code=3, steps=20))
    router.add_scene(_clusters(CENTRES[:1])[0], _clusters(CENTRES[:1], 5, seed=1)[0])
    again = SceneRouter.from_description(router.description())
    again.load_state_dict(router.state_dict())
    x = torch.rand(5, 6)
    assert torch.equal(router.errors(x), again.errors(x))
    assert again.route(x).z.tolist() == router.route(x).z.tolist()


def test_router_rejects_bad_features():
    with pytest.raises(ValueError, match="router training features"):
        SceneRouter(6).add_scene(torch.rand(5, 4), torch.rand(2, 4))
    with pytest.raises(RuntimeError, match="no scene"):
        SceneRouter(6).route(torch.rand(1, 6))


def test_majority_window():
    assert majority([0, 0, 1], 3) == 0
    assert majority([0, 1, 1], 3) == 1
    assert majority([0, 1], 3) == 1          # tie: the most recent
    assert majority([2, 2, 0, 0, 1], 1) == 1


def test_colour_statistics_of_a_flat_image():
    img = torch.zeros(1, 3, 9, 6)
    img[:, 0] = 0.5
    stats = colour_statistics(img)
    assert stats.shape == (1, 21)
    band = stats[0, :7]
    assert torch.allclose(band, torch.tensor([0.5, 0, 0, 0, 0, 0, 0]))
