# The embedded default: real LIBERO-Goal on the CPU, scripted stochastic experts (no VLA weights needed),
# small sizes. `snakemake --cores 2` runs it end to end; see config/README.md for every key.
suite: libero_goal
tasks: all            # every LIBERO-Goal task that has a scripted expert

sim:
  render_backend: egl
  render_quality: lowpoly   # no reflections, no MSAA, visual meshes simplified: the cheapest frame for CPU encoders (benchmarks/render_quality.py)
  cameras: [agentview]
  height: 128
  width: 128
  max_steps: 300
  settle_steps: 10

policy:
  name: scripted_expert
  chunk_size: 10
  temperature: 1.0
  waypoint_sigma: 0.01
  action_sigma: 0.05
  perception_sigma: 0.002
  task_temperature:
    # Rollout temperatures, so that every task's rollout set mixes outcomes: the tasks the expert solves nearly
    # always at temperature 1 (`vlaprobe calibrate --temperatures 1 2 3`, physics only) roll out hotter. The
    # online family's tasks (drawer, push plate, wine rack) roll out under the family's settings.
    put_the_bowl_on_the_stove: 2.0
    put_the_cream_cheese_in_the_bowl: 2.0
    turn_on_the_stove: 3.0
    put_the_wine_bottle_on_top_of_the_cabinet: 2.0

rollouts:
  seed: 0
  blocks: 2
  episodes_per_block: 5
  replan_every: 5
  gamma: 0.99
  mode: sample

# Feature families: a real frozen vision encoder (EfficientNet-Lite0, ImageNet weights shipped on PyPI), a
# language-conditioned family (the same encoder fused with the all-MiniLM-L6-v2 instruction embedding: the
# CPU stand-in for the paper's VLM layers), the instruction embedding alone, the paper's baselines
# (Table 1) and a privileged oracle. On a machine with the weights, add e.g.
#   {name: dinov2_small, kind: dinov2, model: /path/to/dinov2-small, layers: [hidden.6, last]}
backbones:
  - {name: efficientnet_lite0, kind: efficientnet_lite0, layers: [blocks.10, head]}
  - name: efficientnet_minilm
    kind: goal_conditioned
    image: {kind: efficientnet_lite0, layers: [blocks.10, head]}
    fusion: bilinear
  - {name: minilm, kind: minilm}
  - {name: proprio, kind: proprio}
  - {name: random_projection, kind: random_projection, dim: 512, seed: 0}
  - {name: progress, kind: progress}
  - {name: time_to_go, kind: time_to_go}
  - {name: task_onehot, kind: task_onehot}
  - {name: object_state, kind: object_state}   # oracle (not in the paper): the goal in roles, per-object relations, raw state

features:
  batch_size: 16

# Goal swaps: 8 seeded frames per rollout shard, each under the 9 other LIBERO-Goal instructions.
goal_swap:
  frames: 8
  seed: 0
  backbones: [efficientnet_lite0, efficientnet_minilm, minilm]   # vision-only control, fused, language alone

# Probes: 5 seeds per (backbone layer, split), value_mc target, 13 alphas, 5 grouped folds. The primary
# probe (matched-pair table, online scorer) is the language-conditioned family's final layer, the CPU
# stand-in for the paper's Pi0.5 vlm_final_output probe.
probes:
  seeds: [0, 1, 2, 3, 4]
  primary: {backbone: efficientnet_minilm, layer: head, target: value_mc, split: demo, seed: 0}

controls:
  min_gap: 0.2
  rows: test

# Online selection, laptop-sized: the paper's hard-3 (drawer, push plate, wine rack) as one family, 3 servers
# x 2 episodes per task and strategy, K=8, h=5 (the paper: 3 servers, 50-100 episodes per server and task,
# K=16). The scripted expert is the CPU stand-in for Pi0.5: greedy is one seeded draw of its sampler, as
# Pi0.5's decode is one flow-matching draw, so random is greedy's equal in distribution. A task of a family
# rolls out under the family's settings, so the scoring probe is trained on the policy it scores.
online:
  max_steps: 300
  # Rescue branches and the scorer diagnostic on the hard-3: greedy from 4 states per task (its own seeds);
  # where it fails, K candidates at every phase entry and at 25/50/75% of the episode, continued greedily.
  diagnostic:
    families: [hard3]
    states: 4
  families:
    # One knob per task, the temperature (perception and chunk noise together), set so that greedy succeeds
    # 25-45% (the paper's non-ceiling regime), screened physics-only before any value episode: `vlaprobe
    # regime --family hard3 --units 100 --jobs 2` gives each task's greedy and random rates with Wilson
    # intervals, and the online regime table checks the run's own greedy rate.
    - name: hard3
      tasks: [open_the_middle_drawer_of_the_cabinet, push_the_plate_to_the_front_of_the_stove,
              put_the_wine_bottle_on_the_rack]
      strategies: [greedy, random, value]
      episodes_per_server: 2
      servers: {s1: 1111, s2: 2222, s3: 3333}
      # Paired greedy/random units per task, physics only, before any value episode: the power table
      # (results/tables/online_power) says what the family's 6 units per task can detect at their discordance.
      screening: {units: 20, seed: 4242}
      # Declared before any value episode: value against random is the question; value against greedy and
      # the regime come second (Table 3 marks the primary contrast and Holm-corrects the secondary one).
      design: {primary: value-random, secondary: [value-greedy], chosen_by: "vlaprobe regime --family hard3 --units 100"}
      K: 8
      h: 5
      task_overrides:
        open_the_middle_drawer_of_the_cabinet: {temperature: 1.25}
        push_the_plate_to_the_front_of_the_stove: {temperature: 1.5}
        put_the_wine_bottle_on_the_rack: {temperature: 3.0}
