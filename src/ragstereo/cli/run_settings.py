"""A run's settings from its command line: the options of ``run`` (and of ``compare``, which shares
them), a ``--config`` file's values for those left unset, and the preset with every override applied."""

from __future__ import annotations

import argparse
from pathlib import Path

from ragstereo.cli.common import device_option, number, preset_option, size_type

RUN_DEFAULTS = {"benchmark": "synthetic-weather", "method": "rag", "preset": "cpu", "supervision": "supervised",
                "seed": 0}
DETECTION_BENCHMARK = "synthetic-objects"  # the default benchmark of --task detection
TASK_HELP = ("stereo (default); depth: monocular depth from the left view with the same cells, search and growth; "
             "detection: 3D boxes (cars, pedestrians) from the pair, a detection head per scene on the grown stereo "
             "network (default benchmark synthetic-objects). Both with rag, finetune, expert-gate, learn-to-grow, joint")
INIT_HELP = ("where every network starts: pretrained (default: the weights shipped for the preset's network, the "
             "base network and RAG's supernet; from scratch where none ship, as for smoke), scratch, or a "
             "ragstereo pretrain folder")
CONFIG_KEYS = {"command", "benchmark", "method", "preset", "supervision", "seed", "device", "scenes", "settings",
               "init"}
CONFIG_TYPES = {"command": str, "benchmark": str, "method": str, "preset": str, "supervision": str, "seed": int,
                "device": str, "scenes": list, "settings": dict, "init": (dict, str)}
CONFIG_KINDS = {str: "a name", int: "a whole number", list: "a list", dict: "a mapping",
                (dict, str): "a mapping or a folder"}


def run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, help="a run's config.yaml: repeat that run (its benchmark, method, preset, "
                   "seed, supervision and every setting); options given here override the file")
    p.add_argument("--benchmark", help=f"default synthetic-weather ({DETECTION_BENCHMARK} for --task detection)")
    p.add_argument("--task", choices=["stereo", "depth", "detection"], help=TASK_HELP)
    p.add_argument("--method", help="rag (default), finetune, ewc, icarl, expert-gate, learn-to-grow, joint, moe")
    preset_option(p, default=None, help="default cpu")
    p.add_argument("--out", type=Path, help="run folder (default runs/<benchmark>-<method>-<preset>); "
                   "an interrupted run there is resumed")
    p.add_argument("--data-root", type=Path)
    device_option(p)
    p.add_argument("--seed", type=int, help="default 0")
    p.add_argument("--seeds", help="several seeds, e.g. 0,1,2: each its own run (and rendering of a procedural "
                   "benchmark) in OUT/seed<k>/, then their comparison with mean ± std in OUT")
    p.add_argument("--steps", type=number(int, at_least=0, at_most=10 ** 7), help="training iterations per scene (default: the preset's); in self mode the "
                   "adaptation's, where 0 leaves the adaptation out")
    _search_options(p)
    p.add_argument("--grow", choices=["feature", "matching", "both"], help="growth: the parts that grow (default "
                   "both); the other part reuses the first scene's units, frozen (the paper's ablation)")
    p.add_argument("--new-head", action="store_const", const=True, default=None, help="growth: every scene its own "
                   "new disparity head, outside the growth choice (as the RAG reference code; default: the head is "
                   "a growth choice like every layer)")
    p.add_argument("--order", help="the scenes in this order: comma-separated names or 0-based indices of the "
                   "benchmark's scenes (a subset is allowed), or 'reverse'")
    p.add_argument("--supervision", choices=["supervised", "self"],
                   help="self: no training labels of the scenes; search and growth on the colour-transferred "
                   "proxy (synthetic-proxy), training with the photometric loss (default: supervised)")
    p.add_argument("--no-colour-transfer", action="store_true", help="self mode: search and grow on the proxy "
                   "as it is (the ablation of the colour transfer)")
    p.add_argument("--pretrain-steps", type=number(int, at_least=0), help="self mode: supervised steps on the proxy")
    p.add_argument("--adapt-lr", type=number(above=0, at_most=1), help="self mode: learning rate of the adaptation to each scene "
                   "(default: the training one)")
    p.add_argument("--adapt-crop", type=size_type, metavar="HxW", help="self mode: crop of the adaptation to each "
                   "scene (default: the training one)")
    p.add_argument("--bf16", action="store_true", help="bfloat16 autocast (fp32 weights) in training and "
                   "evaluation, on CPU or CUDA; see docs/results.md, Speed on CPU, for its speed and accuracy")
    p.add_argument("--router-similarity", choices=["inverse", "log"], help="the Scene Router's contrastive "
                   "similarity: inverse MSE (default, the paper's; saturates once an autoencoder fits) or -log MSE")
    p.add_argument("--init", help=INIT_HELP)
    p.add_argument("--tensorboard", action="store_true", help="mirror the logs as TensorBoard scalars in "
                   "OUT/tensorboard (losses, validation, search and growth probabilities; the tensorboard extra)")
    p.add_argument("--ewc-lambda", type=number(at_least=0), help="EWC penalty weight")
    p.add_argument("--ewc-mode", choices=["separate", "online"], help="EWC: one Fisher per scene or one running")


def _search_options(p: argparse.ArgumentParser) -> None:
    """The cell search's and the growth's options of ``run``."""
    p.add_argument("--search", choices=["mdenas", "forward"], dest="search_method", help="cell search: mdenas "
                   "(default; the paper's multinomial update on the weight pool) or forward (the pool fine-tuned on "
                   "the scene, then --search-candidates genotypes, the base among them, scored by forward passes "
                   "only, the best few again on a second split; no guard)")
    p.add_argument("--search-candidates", type=number(int, at_least=1), help="forward search: genotypes scored "
                   "(default 24)")
    p.add_argument("--search-scoring", choices=["d1", "epe"], help="mdenas: how a sampled path is scored: d1 (default: "
                   "1 - D1 on a few held-out pairs after recalibration on augmented crops) or epe (-EPE on every "
                   "held-out pair after the same full-size calibration for every path, as the forward search)")
    p.add_argument("--search-epochs", type=number(int, at_least=0), help="cell-search epochs per scene (0: base genotype)")
    p.add_argument("--growth-epochs", type=number(int, at_least=0), help="growth epochs per scene")
    p.add_argument("--update-rule", choices=["additive", "softmax"], help="search and growth: keep probabilities "
                   "additive (default, as MdeNAS's reference) or replace them by their softmax after each update "
                   "(equation 7 as written, as the RAG reference; stays near uniform)")
    p.add_argument("--search-samples", type=number(int, at_least=1), help="search and growth: samples scored per epoch on the same "
                   "weights (1: only the trained one)")
    p.add_argument("--grace-epochs", type=number(int, at_least=0), help="search and growth: epochs of uniform sampling before ranking")
    p.add_argument("--recalibrate", type=number(int, at_least=0), help="search and growth: training batches that rebuild a sample's "
                   "BatchNorm statistics before it is scored (0: off)")
    p.add_argument("--max-skip", type=number(int, at_least=0), help="cell search: at most this many skip edges per "
                   "derived cell (default 2, as P-DARTS and DARTS+); the least confident skips become their best "
                   "other op")
    p.add_argument("--no-skip-cap", action="store_true", help="cell search: no cap on skip edges")
    p.add_argument("--no-inherit", action="store_true", help="new units start from random weights instead of the "
                   "search supernet's")
    p.add_argument("--no-inherit-base", action="store_true", help="from a pretrained start, a scene that keeps "
                   "the base genotype takes its units from the searched pool too (default: from the pretrained base "
                   "network whole; a unit never mixes the two)")
    related = p.add_mutually_exclusive_group()
    related.add_argument("--inherit-related", dest="inherit_related", action="store_const", const=True,
                         help="from the second scene on, new units start from the units of the most related earlier "
                         "scene where they share a tensor (relatedness by the plain autoencoders, as Expert Gate)")
    related.add_argument("--no-inherit-related", dest="inherit_related", action="store_const", const=False,
                         help="new units start from the supernet and the pretrained base only")
    p.add_argument("--related-units", dest="related_units", choices=["shared", "whole"],
                   help="with --inherit-related: copy every tensor a unit shares with the related scene's (shared, "
                   "the default; a cell of another genotype then mixes two weight sets) or a unit whole where its "
                   "cell is the related unit's, else none (whole: one source per unit)")
    p.add_argument("--guard-steps", type=number(int, at_least=0), help="cell search: a derived genotype replaces "
                   "the base one only if it validates better after this many training steps, both from their "
                   "inherited weights (0: always take the derived one; default: the preset's)")
    p.add_argument("--c0", type=number(at_least=0), help="growth: iteration record of old units")
    p.add_argument("--gamma", type=number(above=0), help="growth: old units' probability over the new one's "
                   "(default 1; the paper's 2 reuses 86 %% of each later path at the cpu budget: docs/design.md)")
    p.add_argument("--score", choices=["error", "linear", "reuse"], help="growth validation score")
    p.add_argument("--phi-ratio", type=number(above=0), help="growth: target reused parameters / base parameters")
    p.add_argument("--growth-budget", choices=["literal", "relative"], help="growth: c0 as given (literal, "
                   "default) or as the paper's at its budget of 360 updates, scaled to this run's (relative: at the "
                   "cpu preset's 28 updates c0 10 acts as 0.78)")
    p.add_argument("--adapters", action="store_const", const=True, default=None, help="growth: each layer also offers "
                   "the previous scene's unit with BatchNorm of the new scene's own (its convolutions frozen), beside "
                   "reusing it as it is and a new unit")
    p.add_argument("--growth-guard-steps", type=number(int, at_least=0), help="growth: the reuse guard (ours): "
                   "the grown path, reused units frozen, and a path of new units only each train this many steps, "
                   "and the scene keeps the new path where it validates better (0, default: the grown path)")
    p.add_argument("--growth-target", choices=["open", "cap"], help="growth: the reuse term of the score grows with "
                   "every reused parameter (open, equation 9 as written, default) or up to the target phi only (cap)")


def apply_config(args) -> None:
    """Fill the run options left unset from ``--config`` (a run's config.yaml), then from the defaults."""
    import yaml

    config = {}
    if getattr(args, "config", None) is not None:
        try:
            config = yaml.safe_load(args.config.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"{args.config}: unreadable config ({exc})") from None
        if not isinstance(config, dict):
            raise ValueError(f"{args.config}: a run's config.yaml is a mapping")
        unknown = sorted(set(config) - CONFIG_KEYS)
        if unknown:
            raise ValueError(f"{args.config}: unknown key {unknown[0]!r}; known: {sorted(CONFIG_KEYS)}")
        if config.get("command", "run") != "run":
            raise ValueError(f"{args.config}: a config of {config['command']!r}, not of run")
        for key, kind in CONFIG_TYPES.items():
            if key in config and not (isinstance(config[key], kind) and not isinstance(config[key], bool)):
                raise ValueError(f"{args.config}: {key} must be {CONFIG_KINDS[kind]}, got {config[key]!r}")
        if not all(isinstance(s, str) for s in config.get("scenes", [])):
            raise ValueError(f"{args.config}: scenes must be a list of scene names")
    if getattr(args, "benchmark", None) is None and getattr(args, "task", None) == "detection" and "benchmark" not in config:
        args.benchmark = DETECTION_BENCHMARK
    for key, default in RUN_DEFAULTS.items():
        if getattr(args, key, None) is None:
            setattr(args, key, config.get(key, default))
    if getattr(args, "order", None) is None and config.get("scenes"):  # the scene order the run had
        args.order = ",".join(config["scenes"])
    if getattr(args, "init", None) is None and config:  # the start it had (a run records a pretrained one)
        args.init = config["init"]["folder"] if isinstance(config.get("init"), dict) else "scratch"
    args.config_settings = config.get("settings")


def resolve_preset(args):
    """The preset with the command line's overrides applied (unset options keep the preset's values,
    or the ``--config`` file's)."""
    from dataclasses import replace

    from ragstereo.continual.presets import get_preset, preset_from_dict

    if hasattr(args, "config") and not hasattr(args, "config_settings"):  # run's options, not filled in yet
        apply_config(args)
    settings = getattr(args, "config_settings", None)
    preset = preset_from_dict(settings) if settings is not None else get_preset(args.preset)
    if getattr(args, "task", None) is not None:
        preset = replace(preset, net=replace(preset.net, task=args.task))
    if getattr(args, "steps", None) is not None:  # 0 is meaningful: in self mode, the proxy's training only
        preset = replace(preset, train=replace(preset.train, steps=args.steps))
    if getattr(args, "bf16", False):
        preset = replace(preset, train=replace(preset.train, bf16=True))
    growth = _growth_overrides(args)
    preset = replace(preset, search=_search_overrides(args, preset.search))
    preset = replace(preset, growth=replace(preset.growth, **_loop_overrides(args), **growth))
    if getattr(args, "router_similarity", None) is not None:
        preset = replace(preset, router=replace(preset.router, similarity=args.router_similarity))
    baselines = {k: getattr(args, k) for k in ("ewc_lambda", "ewc_mode") if getattr(args, k, None) is not None}
    if baselines:
        preset = replace(preset, baselines=replace(preset.baselines, **baselines))
    if getattr(args, "supervision", "supervised") == "self":  # c0 and phi of self mode live in preset.selfsup
        preset = replace(preset, selfsup=replace(preset.selfsup, **_selfsup_overrides(args, growth)))
    return preset


def _loop_overrides(args) -> dict:
    """Settings of the MdeNAS loop that the cell search and the growth share."""
    return {k: getattr(args, a) for k, a in (("rule", "update_rule"), ("samples_per_epoch", "search_samples"),
                                             ("grace_epochs", "grace_epochs"), ("recalibrate", "recalibrate"))
            if getattr(args, a, None) is not None}


def _search_overrides(args, search):
    """The cell search's settings with the command line's overrides."""
    from dataclasses import replace

    own = {k: getattr(args, a) for k, a in (("epochs", "search_epochs"), ("guard_steps", "guard_steps"),
                                            ("inherit_related", "inherit_related"), ("related_units", "related_units"),
                                            ("method", "search_method"),
                                            ("candidates", "search_candidates"), ("scoring", "search_scoring"))
           if getattr(args, a, None) is not None}
    if getattr(args, "no_inherit", False):
        own["inherit"] = False
    if getattr(args, "no_inherit_base", False):
        own["inherit_base"] = False
    if getattr(args, "max_skip", None) is not None or getattr(args, "no_skip_cap", False):
        if getattr(args, "max_skip", None) is not None and args.no_skip_cap:
            raise ValueError("--max-skip and --no-skip-cap contradict each other")
        own["max_skip"] = None if args.no_skip_cap else args.max_skip
    if "related_units" in own and not own.get("inherit_related", search.inherit_related):
        raise ValueError("--related-units says how new units start from the related scene's: it needs --inherit-related")
    return replace(search, **_loop_overrides(args), **own)


def _growth_overrides(args) -> dict:
    """The growth settings the command line sets (the search's shared loop settings apart)."""
    growth = {k: getattr(args, a) for k, a in (("epochs", "growth_epochs"), ("c0", "c0"), ("gamma", "gamma"),
                                               ("score", "score"), ("phi_ratio", "phi_ratio"),
                                               ("new_head", "new_head"), ("budget", "growth_budget"),
                                               ("target", "growth_target"), ("adapters", "adapters"),
                                               ("guard_steps", "growth_guard_steps"))
              if getattr(args, a, None) is not None}
    if getattr(args, "grow", None) is not None:
        growth["parts"] = ("feature", "matching") if args.grow == "both" else (args.grow,)
    return growth


def _selfsup_overrides(args, growth: dict) -> dict:
    """Self mode's settings the command line sets (its c0 and phi are growth's options)."""
    selfsup = {k: v for k, v in growth.items() if k in ("c0", "phi_ratio")}
    if getattr(args, "steps", None) is not None:  # in self mode the training per scene is the adaptation
        selfsup["adapt_steps"] = args.steps
    if getattr(args, "no_colour_transfer", False):
        selfsup["transfer"] = False
    if getattr(args, "pretrain_steps", None) is not None:
        selfsup["pretrain_steps"] = args.pretrain_steps
    if getattr(args, "adapt_lr", None) is not None:
        if args.adapt_lr <= 0:
            raise ValueError("--adapt-lr must be positive")
        selfsup["adapt_lr"] = args.adapt_lr
    if getattr(args, "adapt_crop", None) is not None:
        selfsup["adapt_crop"] = args.adapt_crop
    return selfsup
