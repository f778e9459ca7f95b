# Clip collection routes: every scenario type x seeds_per_scenario seeded variants.
# Seeds (and ids) start at 100000, disjoint from the evaluation set's (1000-1159).
name: train
generate:
  scenarios: all
  seeds_per_scenario: 40
  seed_start: 100000
  id_start: 100000
  stride: 1000        # per scenario type: seeds seed_start + k * stride + i
  weathers: 5         # weather id = seed % weathers
