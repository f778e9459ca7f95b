# The paper's inference-speed table (tab:closed_loop_ablationspeed): the time one replan
# adds to the plain VLM's. Measured by python -m deepsight.bench.latency (all rows in one
# process, round-robin, median over repeats); the sweep job runs it once into
# runs/bench/latency/results.json.
#   make sweep-latency    # = python -m deepsight.sweep -m --config-dir sweeps --config-name latency
defaults:
  - sweep_job
  - _self_

routes: []
# The adaptive row mixes CoT-on and CoT-off replans at the full model's closed-loop CoT
# trigger rate on eval (made by make sweep-main_results ARGS="row=full seed=0").
bench_args: [--repeats, "20", --warmup, "2", --threads, "1",
             --eval-dir, "${paths.runs}/train/full/seed0/closed_loop/eval"]

table:
  name: latency
  paper_label: tab:closed_loop_ablationspeed
  caption: Comparison of inference speeds among different end-to-end methods.
  seeds: [0]
  describe: [{key: method, label: Method}, {key: wm, label: WM}, {key: cot, label: CoT}]
  columns:
    - {key: ms, label: Replan (ms), source: "rows.{bench}.total_ms", digits: 1, higher_better: false}
    - {key: added, label: Add. Time %, source: "rows.{bench}.added_pct", digits: 2, higher_better: false}
    - {key: cot, label: +CoT %, source: "rows.{bench}.cot_pct", digits: 2, higher_better: false}
  rows:
    - {id: baseline, method: Qwen2.5-VL, wm: "no", cot: "no", bench: baseline, paper: {added: 0.0}}
    - {id: vae_five, method: FSDrive, wm: "yes", cot: "no", bench: vae_five, paper: {added: 60.71}}
    - {id: wm_no_cot, method: DeepSight, wm: "yes", cot: "no", bench: wm_no_cot, paper: {added: 3.57}}
    - {id: adaptive, method: DeepSight, wm: "yes", cot: adaptive, bench: adaptive, paper: {added: 7.69, cot: 4.12}}
    - {id: full_always, method: DeepSight, wm: "yes", cot: every replan, bench: full_always, paper: {}}
    - {id: full_never, method: DeepSight, wm: "yes", cot: never, bench: full_never, paper: {}}
  claims:
    - {text: "Latent world queries add less time than FSDrive-style autoregressive codes", column: added,
       better: wm_no_cot, worse: vae_five}
    - {text: "DeepSight with adaptive CoT adds less time than FSDrive", column: added, better: adaptive,
       worse: vae_five}
    - {text: "Adaptive CoT costs less than CoT on every replan", column: ms, better: adaptive, worse: full_always}
  notes: |
    The tiny model with random weights on this machine's CPU (one thread), not the 3B model on a GPU:
    the figures are about the ratios of the parts (vision tower, prefill, decoding, follower), not the
    paper's absolute times; on a GPU run python -m deepsight.bench.latency --model qwen2_5_vl_3b
    --device cuda --dtype bfloat16. One replan = what the closed-loop agent does every 0.5 s: the
    vision tower on the 6 new images, one prefill, greedy grammar-constrained decoding, one follower
    step. Added time = (row - baseline) / baseline; +CoT % = (row - wm_no_cot) / baseline; the paper's
    "+7.69 (+4.12)" read as the adaptive row's added time and its CoT share (7.69 = 3.57 + 4.12). The
    adaptive row is (1 - r) x CoT-never + r x CoT-always with r the full model's measured CoT trigger
    rate on eval. "1 run" = one measurement (median over 20 replans), so a claim between rows is judged
    on the numbers as they are, with no spread: rerun make sweep-latency to see the run-to-run change.

hydra:
  sweeper:
    params:
      row: baseline,vae_five,wm_no_cot,adaptive,full_always,full_never
      seed: "0"
