# The paper's Table 4 (tab:closed_loop_ablation): world-model type x frames, closed loop on Dev10.
#   make sweep-world_model    # = python -m deepsight.sweep -m --config-dir sweeps --config-name world_model
defaults:
  - sweep_job
  - _self_

routes: [dev10]

table:
  name: world_model
  paper_label: tab:closed_loop_ablation
  caption: Closed-loop evaluation results in Dev 10 routes for different world modeling methods.
  seeds: [0, 1, 2]
  describe: [{key: type, label: Type}, {key: frames, label: Frame}]
  columns:
    - {key: RC, label: RC, source: closed_loop.dev10.route_completion, digits: 2, higher_better: true}
    - {key: IS, label: IS, source: closed_loop.dev10.infraction_score, digits: 2, higher_better: true}
    - {key: DS, label: DS, source: closed_loop.dev10.driving_score, digits: 2, higher_better: true}
  rows:
    - {id: "1", type: VAE, frames: One, run: vae_one, paper: {RC: 47.56, IS: 0.64, DS: 27.75}}
    - {id: "2", type: DINOv3, frames: One, run: dino_one, paper: {RC: 90.49, IS: 0.83, DS: 74.79}}
    - {id: "3", type: VAE, frames: Five, run: vae_five, paper: {RC: 27.02, IS: 0.66, DS: 14.66}}
    - {id: "4", type: DINOv3, frames: Five, run: dino_five, paper: {RC: 95.95, IS: 0.89, DS: 86.57}}
  claims:
    - {text: "Latent DINOv3 targets beat VAE codes (one frame, ID 2 vs 1)", column: DS, better: "2", worse: "1"}
    - {text: "Five VAE frames do worse than one (ID 1 vs 3)", column: DS, better: "1", worse: "3"}
    - {text: "Five DINOv3 frames beat one (ID 4 vs 2)", column: DS, better: "4", worse: "2"}
  notes: |
    Choices where the paper is silent or the embedded world differs: every Dev10 row trains with
    adaptive CoT on (the training default; one rule for all Dev10 tables). The one-frame rows
    predict one future frame, t + 0.5 s (world.frames 1, world.start 0.5), as FSDrive does, not
    the present frame. The VAE rows generate
    their codes autoregressively before the trajectory (FSDrive-style); the DINOv3 rows regress
    them from parallel queries. ID 4 is the configuration of `full`, `bev_view` and `lambda_1`:
    the sweep trains it once per seed and links the other names to it. Dev10 = the embedded
    world's ten routes, two per ability (conf/routes/dev10.yaml), not the paper's CARLA routes.

hydra:
  sweeper:
    params:
      row: 1,2,3,4
      seed: ${sweep.seeds}
