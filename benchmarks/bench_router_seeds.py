"""Routing accuracy over many router seeds, on the stereo model of one finished run.

    python benchmarks/bench_router_seeds.py --run RUN [--seeds 10] [--out FILE.json]

A run's routers are cheap (a one-layer autoencoder per scene, trained in well under a second), its
stereo training is not, and the router does not change the stereo training. So the spread of routing
accuracy that the routers' own randomness causes is measured here without a second stereo run: the
features of every frame come from the run's saved model (the first scene's frozen Feature Net path and
the colour statistics, exactly what the run's routers read), and the routers are rebuilt scene by scene
for each seed, as the run built them: the Scene Router with the paper's similarity (1 / MSE), the Scene
Router with -log MSE, and Expert Gate's plain autoencoder (the contrastive weight 0). Seed 0 is the
run's own router seed, so its row reproduces the accuracy in the run's ``results.json``.

Accuracy is over every scene's test frames, routed after the last scene, as the run reports it.
The run's data (benchmark, preset, seed) are read from its ``config.yaml``.
"""

from __future__ import annotations

import argparse
import json
import statistics
from dataclasses import replace
from pathlib import Path

VARIANTS = {"scene-router (1/MSE)": {"similarity": "inverse"},
            "scene-router (-log MSE)": {"similarity": "log"},
            "expert-gate (no contrastive term)": {"lam": 0.0}}


def frame_features(run: Path, device):
    """The run's model and, per scene, its router features: (name, train, held out, test)."""
    import torch
    import yaml

    from ragstereo.cli.common import load_stream
    from ragstereo.inference.model import load_model
    from ragstereo.router.features import record_features, scene_features

    config = yaml.safe_load((run / "config.yaml").read_text())
    model, _ = load_model(run / "model", device)
    features = model.features()
    stream = load_stream(config["benchmark"], config.get("data_root"), config["preset"], config["seed"])
    rows = []
    for scene in stream:
        train, held_out = scene_features(features, scene, device)
        with torch.inference_mode():
            test = record_features(features, scene.test, device)
        rows.append((scene.name, train, held_out, test.clone()))
    return config, model, rows


def router_seed(run_seed: int, scene: int, seed: int) -> int:
    """The seed of scene ``scene``'s autoencoder: the run's own for ``seed`` 0 (RAG's ``seed_of``), others beside."""
    from ragstereo.core.seeds import derive_seed

    return derive_seed(run_seed, scene, "router") if seed == 0 else derive_seed(run_seed, scene, "router", seed)


def accuracy(router_config, rows, run_seed: int, seed: int) -> dict:
    """Build the routers scene by scene with seed ``seed`` (0: the run's own), route every test frame."""
    import torch

    from ragstereo.router.router import SceneRouter

    router = SceneRouter(rows[0][1].shape[1], router_config)
    for i, (_, train, held_out, _) in enumerate(rows):
        router.add_scene(train, held_out, router_seed(run_seed, i, seed))
    per_scene = []
    for i, (_, _, _, test) in enumerate(rows):
        chosen = router.route(test).scene
        per_scene.append(float((chosen == i).float().mean()))
    frames = [len(r[3]) for r in rows]
    total = sum(a * n for a, n in zip(per_scene, frames)) / sum(frames)
    return {"accuracy": total, "per_scene": per_scene, "seed": seed, "torch_threads": torch.get_num_threads()}


def main() -> None:
    import torch

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, required=True, help="a finished rag run folder (model/, config.yaml)")
    parser.add_argument("--seeds", type=int, default=10, help="router seeds, 0 the run's own (default 10)")
    parser.add_argument("--out", type=Path, help="write every seed's figures to this JSON file")
    args = parser.parse_args()
    device = torch.device("cpu")
    config, model, rows = frame_features(args.run, device)
    base = model.router("scene-router").config
    recorded = (json.loads((args.run / "results.json").read_text()).get("routing") or {}).get("routers", {})
    names = [r[0] for r in rows]
    print(f"{args.run}: {config['benchmark']} ({', '.join(names)}), preset {config['preset']}, run seed "
          f"{config['seed']}; {sum(len(r[3]) for r in rows)} test frames; router seeds 0..{args.seeds - 1}")
    print("| router | accuracy (%) mean ± std | min | max | " + " | ".join(names) + " | seed 0 | run's |")
    print("|---|---|---|---|" + "---|" * len(names) + "---|---|")
    report = {"run": str(args.run), "scenes": names, "variants": {}}
    for label, change in VARIANTS.items():
        results = [accuracy(replace(base, **change), rows, config["seed"], s) for s in range(args.seeds)]
        acc = [100 * r["accuracy"] for r in results]
        scenes = [statistics.mean(100 * r["per_scene"][i] for r in results) for i in range(len(names))]
        run_name = "expert-gate" if change.get("lam") == 0.0 else "scene-router"
        mine = recorded.get(run_name, {}).get("accuracy")
        matches = (change.get("similarity", base.similarity) == base.similarity) or change.get("lam") == 0.0
        shown = f"{100 * mine:.1f}" if mine is not None and matches else "-"
        spread = statistics.stdev(acc) if len(acc) > 1 else 0.0
        print(f"| {label} | {statistics.mean(acc):.1f} ± {spread:.1f} | {min(acc):.1f} | {max(acc):.1f} | "
              + " | ".join(f"{a:.1f}" for a in scenes) + f" | {acc[0]:.1f} | {shown} |")
        report["variants"][label] = results
    if args.out:
        args.out.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
