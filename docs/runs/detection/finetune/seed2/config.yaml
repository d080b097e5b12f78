command: run
benchmark: synthetic-objects
method: finetune
preset: cpu
supervision: supervised
seed: 2
device: cpu
scenes:
- kitti-1
- kitti-2
- kitti-3
settings:
  name: cpu
  synthetic:
    height: 120
    width: 264
    train: 100
    test: 25
  net:
    maxdisp: 36
    feature_width: 8
    matching_width: 8
    feature_path:
    - 0
    - 1
    - 1
    - 0
    matching_path:
    - 0
    - 1
    - 2
    - 2
    - 1
    - 1
    - 0
    - 0
    volume_layout: whd
    task: detection
    max_depth: 80.0
    classes:
    - Car
    - Pedestrian
  train:
    steps: 300
    batch_size: 2
    crop:
    - 72
    - 144
    lr: 0.001
    weight_decay: 0.0
    schedule: cosine
    warmup: 20
    grad_clip: 1.0
    augment: true
    val_every: 100
    supervision: supervised
    smooth_weight: 0.1
    workers: 0
    bf16: false
    eval_batch: 4
    retexture: 0.0
  search:
    epochs: 8
    steps_per_epoch: 8
    val_pairs: 4
    alpha: 0.01
    update: all
    rule: additive
    estimator: mean
    ranking: mean
    samples_per_epoch: 4
    grace_epochs: 1
    recalibrate: 2
    schedule: constant
    edge_ranking: non-skip
    max_skip: 2
    inherit: true
    inherit_base: true
    inherit_related: false
    related_units: shared
    guard_steps: 50
    method: mdenas
    candidates: 24
    rescore: 3
    calibration_pairs: 4
    scoring: d1
  growth:
    epochs: 8
    steps_per_epoch: 8
    val_pairs: 4
    alpha: 0.01
    update: all
    rule: additive
    estimator: mean
    ranking: dominance
    samples_per_epoch: 4
    grace_epochs: 1
    recalibrate: 2
    schedule: constant
    c0: 10.0
    gamma: 1.0
    score: reuse
    mu: 0.9
    phi_ratio: 0.5
    parts:
    - feature
    - matching
    new_head: false
    budget: literal
    adapters: false
    target: open
    reuse_offset: 1.0
    guard_steps: 0
  router:
    code: 16
    steps: 400
    lr: 0.01
    weight_decay: 0.0001
    tau: 2.0
    lam: 0.1
    scale: 0.5
    unknown_z: 4.0
    window: 1
    similarity: inverse
  baselines:
    ewc_lambda: 100.0
    ewc_mode: separate
    ewc_gamma: 1.0
    fisher_samples: 32
    memory: 0.1
    distill_weight: 1.0
    relatedness: 0.85
    moe_k: 2
    moe_balance: 0.01
  selfsup:
    proxy: synthetic-proxy
    pretrain_steps: 300
    c0: 5.0
    phi_ratio: 1.0
    transfer: true
    adapt_lr: 0.0001
    adapt_crop:
    - 120
    - 252
    adapt_steps: 100
init:
  folder: pretrained:cpu-detection
  steps: 8000
  supernet: false
  supernet_steps: null
  weights:
    base: weights-5236b075f1b18ae4.safetensors
    supernet: null
