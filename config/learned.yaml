# The learned imitation policy as the protocol's subject, on the CPU: the scripted experts demonstrate every
# LIBERO-Goal task, a flow-matching chunk policy is trained on their successful episodes (frozen
# EfficientNet-Lite0 agent view, proprioception, MiniLM instruction; `learned:`), and that policy then makes
# the rollouts, is probed on its own layers beside EfficientNet and the baselines, and is steered online by
# the probe on its own final layer over its own sampled chunks.
#   snakemake --cores 2 --configfile config/learned.yaml
# Its published results are on the docs' results pages (docs/results), each from a run of this file as written.
suite: libero_goal
tasks: all

sim:
  render_backend: egl
  render_quality: fast
  cameras: [agentview]
  height: 128
  width: 128
  max_steps: 300
  settle_steps: 10

learned:
  demos: {blocks: 2, episodes_per_block: 10, temperature: 0.3, seed: 7}
  model: {chunk_size: 10, image_layers: [head], width: 256, depth: 3, epochs: 40, seed: 0}
  threads: 2

policy:
  name: learned        # checkpoint: the DAG's results/policies/learned/policy.pt
  temperature: 1.0     # its rollouts sample chunks at unit noise: its own successes and failures

rollouts:
  seed: 0
  blocks: 2
  episodes_per_block: 5
  replan_every: 5
  gamma: 0.99
  mode: sample

backbones:
  - {name: learned, kind: learned_policy, layers: [input, trunk.0, trunk.1, trunk.2, final]}
  - {name: efficientnet_lite0, kind: efficientnet_lite0, layers: [blocks.10, head]}
  - {name: minilm, kind: minilm}
  - {name: proprio, kind: proprio}
  - {name: random_projection, kind: random_projection, dim: 512, seed: 0}
  - {name: progress, kind: progress}
  - {name: time_to_go, kind: time_to_go}
  - {name: task_onehot, kind: task_onehot}

features:
  batch_size: 16

goal_swap:
  frames: 8
  seed: 0
  backbones: [learned, efficientnet_lite0, minilm]

# The primary probe (matched pairs, online scorer): the policy's own final layer, the analogue of the
# paper's Pi0.5 vlm_final_output probe.
probes:
  seeds: [0, 1, 2, 3, 4]
  primary: {backbone: learned, layer: final, target: value_mc, split: demo, seed: 0}

controls:
  min_gap: 0.2
  rows: test

online:
  max_steps: 300
  diagnostic:
    families: [learned]
    states: 4
  families:
    # The tasks where the policy's greedy success was 20-50% in its screening, declared before any value
    # episode (`python tools/learned_policy.py --out <dir> --demos 20 --states 20`: these demonstration
    # settings, model and seeds; 20 states per task, Wilson 95%); the other seven sat higher.
    - name: learned
      tasks: [open_the_middle_drawer_of_the_cabinet, open_the_top_drawer_and_put_the_bowl_inside,
              push_the_plate_to_the_front_of_the_stove]
      # reward_only: Procedure 1 without the probe (a successful branch first, else the first candidate:
      # LIBERO's reward is the success flag), to separate the probe's share from the success lookahead.
      strategies: [greedy, random, value, reward_only]
      episodes_per_server: 2
      servers: {s1: 1111, s2: 2222, s3: 3333}
      screening: {units: 10, seed: 4242}   # the power table of these 6 units per task
      K: 8
      h: 5
