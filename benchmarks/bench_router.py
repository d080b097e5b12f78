"""Scene Router overhead per frame against the stereo forward of one path, in the same run, and
the cost of a grown model's path against the base network with the same genotype.

    python benchmarks/bench_router.py [--preset cpu] [--model RUN_OR_MODEL_DIR] [--repeats 20]

Without ``--model`` a four-scene model is grown at the preset's size (random weights: timing
does not depend on them): scene 1 reuses the Feature Net of scene 0, scenes 2 and 3 reuse every
other layer, and a router is fitted on the features of random images. Timings are medians over
``--repeats`` runs, taken in turn (route, path, base) so that machine noise hits all three alike.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def grown_model(preset, scenes: int = 4):
    import torch

    from ragstereo.inference.model import ScenePaths
    from ragstereo.nn.genotype import BASE_GENOTYPE
    from ragstereo.nn.growing import GrowingNet
    from ragstereo.nn.network import feature_layers
    from ragstereo.router.router import SceneRouter

    net = GrowingNet(preset.net)
    shared = set(feature_layers(preset.net))
    for s in range(scenes):
        net.scene_genotypes.append(BASE_GENOTYPE)
        path = []
        for k, (name, unit) in enumerate(net.new_units(BASE_GENOTYPE).items()):
            reuse = s > 0 and (name in shared if s == 1 else k % 2 == 0)
            path.append(0 if reuse else net.add_unit(name, unit, s, s))
        net.paths.append(path)
    net.eval()
    model = ScenePaths(net, [f"scene{s}" for s in range(scenes)])
    h, w = preset.synthetic.height, preset.synthetic.width
    features = model.features()
    router = SceneRouter(features.dim, preset.router)
    with torch.inference_mode():
        samples = [features(torch.rand(24, 3, h, w) * (0.5 + 0.5 * s / scenes)) for s in range(scenes)]
    for s, x in enumerate(samples):
        router.add_scene(x[:20].clone(), x[20:].clone(), seed=s)
    return ScenePaths(net, model.scenes, {"scene-router": router}).eval()


def main() -> None:
    import torch

    from ragstereo.inference.model import load_model
    from ragstereo.nn.network import StereoNet, count_parameters
    from ragstereo.continual.presets import get_preset

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--model", help="a trained continual model (run folder or model folder)")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, help="torch threads (default: torch's)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    preset = get_preset(args.preset)
    if args.model:
        from pathlib import Path

        path = Path(args.model)
        model, _ = load_model(path / "model" if (path / "model" / "manifest.json").is_file() else path)
    else:
        model = grown_model(preset)
    net = model.net
    h, w = preset.synthetic.height, preset.synthetic.width
    left, right = torch.rand(1, 3, h, w), torch.rand(1, 3, h, w)
    scene = len(net.paths) - 1
    base = StereoNet(net.config, net.scene_genotypes[scene]).eval()
    features = model.features()
    router = next(iter(model.routers.values()))
    runs = {
        "route": lambda: model.route(left),
        "features": lambda: features(left),
        "path": lambda: net.forward_scene(scene, left, right),
        "base": lambda: base(left, right),
    }
    times = {k: [] for k in runs}
    with torch.inference_mode():
        for fn in runs.values():
            fn()  # warm-up
        x = features(left)
        for _ in range(args.repeats):
            for key, fn in runs.items():
                start = time.perf_counter()
                fn()
                times[key].append(1000 * (time.perf_counter() - start))
        ae_times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            router.route(x)
            ae_times.append(1000 * (time.perf_counter() - start))
    ms = {k: statistics.median(v) for k, v in times.items()}
    ms["autoencoders"] = statistics.median(ae_times)
    path_params, _ = net.path_parameters(net.paths[scene], scene)
    result = {"preset": args.preset, "image": [h, w], "scenes": len(net.paths), "threads": torch.get_num_threads(),
              "ms": {k: round(v, 2) for k, v in ms.items()},
              "routing_overhead": round(ms["route"] / ms["path"], 4),
              "path_vs_base": round(ms["path"] / ms["base"], 4),
              "params": {"model": count_parameters(net), "path": path_params, "base": count_parameters(base)}}
    print(f"{args.preset} {h}x{w}, {len(net.paths)} scenes, {result['threads']} threads: routing {ms['route']:.1f} ms "
          f"(features {ms['features']:.1f} ms, autoencoders {ms['autoencoders']:.2f} ms), one path "
          f"{ms['path']:.1f} ms -> overhead {100 * result['routing_overhead']:.1f} %; base network "
          f"{ms['base']:.1f} ms (path / base {result['path_vs_base']:.3f}); parameters model "
          f"{result['params']['model']:,}, path {path_params:,}, base {result['params']['base']:,}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
