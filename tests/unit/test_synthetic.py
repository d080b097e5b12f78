import numpy as np
import pytest

from ragstereo.data.synthetic import RenderSize, SceneSpec, occlusion_mask, render_stereo_pair
from ragstereo.data.synthetic.textures import pulse_coverage
from ragstereo.data.synthetic.worlds import ROAD_TYPES

CAM = RenderSize(60, 132, 1, 1).camera()


def _warp_right_to_left(right, disp):
    h, w = disp.shape
    xs = np.arange(w)[None] - disp
    x0 = np.clip(np.floor(xs).astype(int), 0, w - 2)
    frac = (xs - x0)[..., None]
    rows = np.arange(h)[:, None]
    inside = (xs >= 0) & (xs <= w - 1)
    return right[rows, x0] * (1 - frac) + right[rows, x0 + 1] * frac, inside


@pytest.mark.parametrize("road", sorted(ROAD_TYPES))
def test_right_view_warped_by_ground_truth_matches_left(road):
    pair = render_stereo_pair(SceneSpec("t", "neutral", (road,)), CAM, seed=3, index=1)
    occ = occlusion_mask(pair["disparity"], pair["valid"], pair["disparity_right"])
    warped, inside = _warp_right_to_left(pair["right_clean"], pair["disparity"])
    ok = pair["valid"] & ~occ & inside
    assert ok.mean() > 0.4
    err = np.abs(warped - pair["left_clean"]).mean(-1)[ok]
    # exact geometry and footprint-filtered textures: about 1/255 on average, edges aside
    assert err.mean() < 0.01
    assert np.median(err) < 0.005


def test_wrong_disparity_breaks_the_match():
    pair = render_stereo_pair(SceneSpec("t", "neutral", ("city",)), CAM, seed=3, index=1)
    warped, inside = _warp_right_to_left(pair["right_clean"], pair["disparity"] + 2.0)
    ok = pair["valid"] & inside
    assert np.abs(warped - pair["left_clean"]).mean(-1)[ok].mean() > 0.02


def test_generation_is_deterministic_per_pair():
    spec = SceneSpec("s", "rainy", ("city", "campus"))
    a = render_stereo_pair(spec, CAM, seed=7, index=4)
    b = render_stereo_pair(spec, CAM, seed=7, index=4)
    c = render_stereo_pair(spec, CAM, seed=8, index=4)
    np.testing.assert_array_equal(a["left"], b["left"])
    np.testing.assert_array_equal(a["disparity"], b["disparity"])
    assert not np.array_equal(a["left"], c["left"])


def test_disparity_is_positive_and_sky_invalid():
    pair = render_stereo_pair(SceneSpec("s", "neutral", ("open-road",)), CAM, seed=0, index=0)
    d, valid = pair["disparity"], pair["valid"]
    assert np.all(d[valid] > 0)
    assert not valid[0].all()  # the top row sees sky on an open road
    assert valid[-1].all()     # the bottom row sees the road
    # the road's disparity grows toward the bottom of the image
    assert d[-1, CAM.width // 2] > d[CAM.height * 3 // 4, CAM.width // 2]


def test_fog_follows_depth():
    clear = render_stereo_pair(SceneSpec("s", "neutral", ("city",)), CAM, seed=1, index=0)
    fog = render_stereo_pair(SceneSpec("s", "foggy", ("city",)), CAM, seed=1, index=0)
    depth = fog["depth"]
    finite = np.isfinite(depth)
    near, far = finite & (depth < np.percentile(depth[finite], 20)), finite & (depth > 60)
    airlight = fog["left"][~finite].mean(0)  # the sky is pure airlight (t = 0)
    gap = np.abs(fog["left"] - airlight).mean(-1)
    # I = J t + A (1 - t): far pixels are pulled toward the airlight
    assert gap[far].mean() < 0.5 * gap[near].mean()
    assert np.array_equal(clear["disparity"], fog["disparity"])


def test_rain_differs_between_views_beyond_geometry():
    pair = render_stereo_pair(SceneSpec("s", "rainy", ("city",)), CAM, seed=2, index=0)
    occ = occlusion_mask(pair["disparity"], pair["valid"], pair["disparity_right"])
    warped, inside = _warp_right_to_left(pair["right"], pair["disparity"])
    ok = pair["valid"] & ~occ & inside
    # noise and streaks are drawn per view, so the styled pair no longer matches exactly
    assert np.abs(warped - pair["left"]).mean(-1)[ok].mean() > 0.015


def test_weathers_are_distinguishable_by_look():
    def stats(weather):
        imgs = [render_stereo_pair(SceneSpec(weather, weather, ("city", "residential")), CAM, 0, i)["left"]
                for i in range(3)]
        luma = [img @ [0.299, 0.587, 0.114] for img in imgs]
        return np.mean([l.mean() for l in luma]), np.mean([l.std() for l in luma])

    cloudy, foggy, rainy, sunny = (stats(w) for w in ("cloudy", "foggy", "rainy", "sunny"))
    assert rainy[0] < cloudy[0] - 0.15            # rain is dark
    assert sunny[1] > 1.5 * cloudy[1]            # sun is contrasty, cloud is flat
    assert foggy[0] > cloudy[0]                   # fog is bright


def test_pulse_coverage_is_a_box_filter():
    x = np.linspace(0, 10, 10001)
    cov = pulse_coverage(x, np.full_like(x, 0.1), period=1.0, lo=0.25, hi=0.75)
    assert cov.min() == 0.0 and cov.max() == 1.0
    assert cov.mean() == pytest.approx(0.5, abs=1e-3)
    # a footprint wider than many periods sees the mean duty
    wide = pulse_coverage(x, np.full_like(x, 20.0), period=1.0, lo=0.25, hi=0.75)
    assert np.allclose(wide[(x > 3) & (x < 7)], 0.5, atol=0.03)


def test_flying_pairs_cover_the_disparity_range_in_front_of_a_closed_background():
    spec = SceneSpec("flying", "any", ("flying",))
    pairs = [render_stereo_pair(spec, CAM, seed=0, index=i) for i in range(4)]
    d = np.concatenate([p["disparity"][p["valid"]] for p in pairs])
    nearest = CAM.focal * CAM.baseline * (1 / 2.5)  # the nearest box's disparity
    assert np.percentile(d, 5) < 0.1 * nearest and np.percentile(d, 90) > 0.5 * nearest
    assert d.max() <= nearest + 1e-6
    # no sky: a wall closes every view
    assert all(p["valid"].mean() > 0.99 for p in pairs)


def _plain_material():
    from ragstereo.data.synthetic.textures import Material
    return Material((0.5, 0.5, 0.5), noise_amp=0.3, noise_freq=3.0, octaves=3, seed=1)


def test_a_slanted_quad_has_the_exact_disparity_of_its_plane():
    from ragstereo.data.synthetic.render import Quad, World, disparity_from_depth, render_view

    tilt = np.radians(60)
    axis_r = (0.0, np.cos(tilt), np.sin(tilt))  # turned about X: a ramp receding upwards
    quad = Quad((0.0, 0.0, 6.0), (1.0, 0.0, 0.0), axis_r, (40.0, 3.0), _plain_material())
    world = World(ground=[(-np.inf, np.inf, _plain_material())], quads=[quad], ground_y=1e9)
    view = render_view(world, CAM, 0.0)
    disp, valid = disparity_from_depth(view.depth, CAM)
    hit = valid & (view.depth < 1e8)
    assert 0.2 < hit.mean() < 1.0
    # a plane's inverse depth is affine in the pixel coordinates: so is its disparity
    v, u = np.nonzero(hit)
    design = np.stack([u, v, np.ones_like(u)], 1).astype(np.float64)
    coef, *_ = np.linalg.lstsq(design, disp[hit].astype(np.float64), rcond=None)
    assert np.abs(design @ coef - disp[hit]).max() < 1e-3
    assert abs(coef[1]) > 0.05 and abs(coef[0]) < 1e-6  # it slants along the rows only
    # the plane is z = 6 + y tan(tilt): the ray (a, b, 1) meets it at z = 6 / (1 - b tan(tilt))
    rows, cols = np.nonzero(hit)
    b = (rows - CAM.cy) / CAM.focal
    assert np.allclose(view.depth[rows, cols], 6.0 / (1 - b * np.tan(tilt)), rtol=1e-9)


def test_a_quad_seen_from_behind_its_extent_is_missed():
    from ragstereo.data.synthetic.render import Quad, World, render_view

    quad = Quad((0.0, 0.0, -5.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (10.0, 10.0), _plain_material())
    view = render_view(World(ground=[(-np.inf, np.inf, _plain_material())], quads=[quad], ground_y=1e9), CAM, 0.0)
    assert (view.depth > 1e8).all()


def test_flying_planes_put_a_floor_at_the_drawn_height_and_slanted_surfaces_in_view():
    from ragstereo.data.synthetic.worlds import build_world

    spec = SceneSpec("flying", "any", ("flying-planes",))
    pair = render_stereo_pair(spec, CAM, seed=0, index=2)
    world = build_world("flying-planes", np.random.default_rng(0), 0.0)
    assert 0.8 <= world.ground_y <= 2.5 and 4 <= len(world.quads) <= 12
    assert all(abs(np.linalg.norm(q.normal) - 1) < 1e-9 for q in world.quads)
    d = pair["disparity"][pair["valid"]]
    assert pair["valid"].mean() > 0.99 and np.percentile(d, 95) > 10
